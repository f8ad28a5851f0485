"""What happened to every true leaf the default flow did not find (IoU < 0.5), tallied by cause.

    python benchmarks/leaf_fates.py [--family test-field] [--scene NAME ...] [--true-shares] [--set STAGE.PARAM=V]
                                    [--verbose]

Each scene of the family runs through the default flow's stages up to ``plants.stems`` (plant
height given). Every true leaf no predicted leaf matches at IoU >= 0.5 gets one fate
(:func:`leaf_fates`):

* ``stem`` / ``unassigned``: more than half its points went to the stem / to no leaf;
* ``merged-same-plant`` / ``merged-other-plant``: the prediction holding most of its points is
  mostly another true leaf (or less than half this one): of the same / of another true plant;
* ``split``: that prediction is mostly this leaf but holds less than half of it (k pieces);
* ``cut-and-merged``: it is mostly this leaf and holds at least half of it, yet their IoU is
  under 0.5 (a piece of it elsewhere and other points added).

It also gives the share of the true leaf points that the skeleton's share-out between roots
(one tree per stem in a cluster holding several plants, ``skeleton.level_set``) put in the tree
of another plant, and the share outside their own leaf's main tree (the tree holding most of that
leaf): SKF cannot follow a leaf across two trees, so a leaf cut there comes out in pieces, its
far piece joined to a leaf of the other plant. A leaf put whole in another plant's tree counts in
the first share only, and is segmented whole (its plant is settled later, ``plants.stems``); the
second share is the cut. With ``--true-shares`` every cluster of
several roots is skeletonised and segmented again with its points shared out by their true plant
(``build_skeleton(shares=...)``), beside the same two steps with the flow's own share-out: the
leaf recall / precision the segmentation reaches once the share-out is right. Diagnosis only:
nothing is chosen here.
"""

from __future__ import annotations

import argparse
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

STEM_CLASS = 1  # laiflow.cloud.PointClass.STEM
FLOW_STAGES = (
    "ground.ransac_plane",
    "denoise.statistical_outlier",
    "scale.plant_height",
    "cluster.euclidean",
    "skeleton.level_set",
    "segment.skf",
    "plants.stems",
)


def leaf_fates(
    pred_leaf: np.ndarray, stem: np.ndarray, true_leaf: np.ndarray, plant_of_leaf: dict[int, int]
) -> dict[int, str]:
    """The fate of every true leaf no prediction matches at IoU >= 0.5 (module docstring).

    Parameters
    ----------
    pred_leaf, true_leaf : (N,) ndarray of int
        Predicted / true leaf of every point, -1 for none.
    stem : (N,) ndarray of bool
        Points the flow gave to a stem.
    plant_of_leaf : dict of int to int
        True plant of every true leaf.

    Returns
    -------
    dict of int to str
        True leaf id to its fate, for the unmatched leaves only.

    Examples
    --------
    >>> t = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    >>> p = np.full(9, 5)  # three leaves in one prediction (IoU 1/3 each); leaf 2 of another plant
    >>> leaf_fates(p, np.zeros(9, bool), t, {0: 0, 1: 0, 2: 1})
    {0: 'merged-same-plant', 1: 'merged-same-plant', 2: 'merged-other-plant'}
    """
    from laiflow.evaluate import match_instances

    pred_leaf, true_leaf = np.asarray(pred_leaf), np.asarray(true_leaf)
    stem = np.asarray(stem, dtype=bool)
    m = match_instances(pred_leaf, true_leaf, threshold=0.5)
    p_ids, p_size = np.unique(pred_leaf[pred_leaf >= 0], return_counts=True)
    size_of = dict(zip(p_ids.tolist(), p_size.tolist()))
    out: dict[int, str] = {}
    for t in m.unmatched_true:
        sel = true_leaf == t
        n = int(sel.sum())
        if (stem[sel]).mean() > 0.5:
            out[t] = "stem"
            continue
        if ((pred_leaf[sel] < 0) & ~stem[sel]).mean() > 0.5:
            out[t] = "unassigned"
            continue
        ps, cnt = np.unique(pred_leaf[sel][pred_leaf[sel] >= 0], return_counts=True)
        if not len(ps):
            out[t] = "stem"  # half stem, half no leaf
            continue
        p, c = int(ps[np.argmax(cnt)]), int(cnt.max())
        inside = true_leaf[pred_leaf == p]
        owners, votes = np.unique(inside[inside >= 0], return_counts=True)
        major = int(owners[np.argmax(votes)])
        if major != t or c < 0.5 * size_of[p]:
            other = major if major != t else int(owners[np.argsort(-votes)[1]]) if len(owners) > 1 else t
            same = plant_of_leaf.get(other) == plant_of_leaf.get(t)
            out[t] = "merged-same-plant" if same else "merged-other-plant"
        elif c < 0.5 * n:
            out[t] = "split"
        else:
            out[t] = "cut-and-merged"
    return out


def tree_share(flow_data: Any, true_plant: np.ndarray, true_leaf: np.ndarray) -> tuple[int, int, int]:
    """(true leaf points in the skeleton tree of another plant, outside their leaf's main tree, true leaf points).

    Summed over the clusters. A tree's plant is the true plant of the point its root stands on;
    clusters of one tree count as right. A leaf's main tree is the one holding most of its points
    in that cluster. ``true_plant`` and ``true_leaf`` are per row of ``flow_data.cloud`` (-1: none).

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> sk = NS(root_points=np.array([0, 4]), node_root=np.array([0, 1]), point_node=np.array([0, 0, 0, 1, 1, 1]))
    >>> fd = NS(skeletons={0: NS(rows=np.arange(6), skeleton=sk)})
    >>> # leaf 7 (plant 0) has two points in plant 1's tree; leaf 8 (plant 1) lies whole in it
    >>> tree_share(fd, np.array([0, 0, 0, 0, 1, 1]), np.array([-1, 7, 7, 7, 8, 8]))
    (1, 1, 5)
    """
    wrong = cut = total = 0
    for cs in flow_data.skeletons.values():
        sk = cs.skeleton
        tp = true_plant[cs.rows]
        tl = true_leaf[cs.rows]
        ok = (tp >= 0) & (tl >= 0)
        total += int(ok.sum())
        if len(sk.root_points) < 2:
            continue
        tree = sk.node_root[sk.point_node]
        wrong += int((tp[sk.root_points][tree] != tp)[ok].sum())
        _, leaf = np.unique(tl[ok], return_inverse=True)
        per = np.zeros((int(leaf.max()) + 1, int(tree.max()) + 1), dtype=np.int64)
        np.add.at(per, (leaf.ravel(), tree[ok]), 1)
        cut += int((per.sum(axis=1) - per.max(axis=1)).sum())
    return wrong, cut, total


def resegment(flow_data: Any, true_plant: np.ndarray, *, true_shares: bool) -> np.ndarray:
    """Leaf of every row of ``flow_data.cloud`` from the skeleton and SKF stages' defaults, cluster by cluster.

    With ``true_shares`` a cluster of several roots is skeletonised with each point in the tree of
    the root standing on its true plant (the nearest root for a plant with none or a point of none).
    Leaves of fewer than the ``segment.skf`` stage's ``min_leaf_points`` are no leaves, as there.
    """
    from laiflow.geometry._core.thinning import GRAPH_POINTS
    from laiflow.geometry.plants.stems import stems_in_cluster
    from laiflow.geometry.segment.leaves import segment_leaves
    from laiflow.geometry.skeleton.level_sets import build_skeleton
    from laiflow.stages.segment import LevelSetSkeleton, Skf

    up, offset = flow_data.metric_plane()
    spacing = flow_data.spacing_m
    stems = flow_data.scene_stems()
    weight = LevelSetSkeleton.Params().normal_weight
    min_points = Skf.Params().min_leaf_points
    out = np.full(len(flow_data.cloud.points), -1, dtype=np.int64)
    next_id = 0
    for cs in flow_data.skeletons.values():
        pts = flow_data.metric(cs.rows)
        mine = [stems[i] for i in stems_in_cluster(pts, stems, spacing=spacing)]
        roots = np.array([s.foot for s in mine]) if mine else None
        shares = None
        if true_shares and len(mine) > 1:
            tp = true_plant[cs.rows]
            foot_plant = tp[cKDTree(pts).query(roots)[1]]
            root_of_plant = {int(p): r for r, p in reversed(list(enumerate(foot_plant.tolist()))) if p >= 0}
            shares = np.array([root_of_plant.get(int(p), -1) for p in tp.tolist()], dtype=np.int64)
        sk = build_skeleton(
            pts,
            up=up,
            offset=offset,
            spacing=spacing,
            roots=roots,
            max_points=GRAPH_POINTS,
            normal_weight=weight,
            shares=shares,
        )
        seg = segment_leaves(pts, sk, up=up, offset=offset, spacing=spacing)
        for k in range(seg.n_leaves):
            sel = seg.leaf == k
            if sel.sum() >= min_points:
                out[cs.rows[sel]] = next_id
                next_id += 1
    return out


def wrong_plant(result: Any, true_plant: np.ndarray, match: Any, plant_of: dict[int, int]) -> int:
    """Matched leaves (IoU >= 0.5) given to a plant other than their own.

    A found plant is the true plant of most of its stem points (of all its points without
    any); a leaf's plant is the majority ``plant_id`` of its points. ``true_plant`` is per row
    of ``result.cloud``.
    """
    cloud = result.cloud
    stem = cloud.cls == STEM_CLASS
    found = {}
    for k in np.unique(cloud.plant_id[cloud.plant_id >= 0]).tolist():
        mine = (cloud.plant_id == k) & (true_plant >= 0)
        v = true_plant[mine & stem] if (mine & stem).any() else true_plant[mine]
        found[k] = int(np.bincount(v).argmax()) if len(v) else -1
    n = 0
    for p, t, _ in match.pairs:
        v = cloud.plant_id[cloud.leaf_id == p]
        v = v[v >= 0]
        n += not len(v) or found.get(int(np.bincount(v).argmax())) != plant_of.get(t)
    return n


def run_scene(spec: Any, *, true_shares: bool = False, overrides: list[str] | None = None) -> dict[str, Any]:
    """One scene through the flow: its fates, the tree share and recall / precision."""
    import laiflow
    from laiflow.evaluate import match_instances
    from laiflow.synth import load_truth, write_scene

    flow = {"laiflow": 1, "name": "fates", "description": "to plants", "stages": [{"type": t} for t in FLOW_STAGES]}
    scene = spec.make()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.ply"
        write_scene(scene, path)
        loaded = load_truth(path)
        assert loaded is not None
        truth, labels = loaded
        res = laiflow.run(
            path, flow, plant_height=float(truth["tallest_plant_height_m"]), overrides=overrides, progress=False
        )
    rows = res.cloud.row_index
    t_leaf = np.asarray(labels["leaf_id"])[rows]
    t_plant = np.asarray(labels["plant_id"])[rows]
    plant_of = {}
    for t in np.unique(t_leaf[t_leaf >= 0]).tolist():
        v = t_plant[t_leaf == t]
        plant_of[int(t)] = int(np.bincount(v[v >= 0]).argmax()) if (v >= 0).any() else -1
    area = {int(lf["id"]): float(lf["area_m2"]) for lf in truth["leaves"]}
    fates = leaf_fates(res.cloud.leaf_id, res.cloud.cls == STEM_CLASS, t_leaf, plant_of)
    m = match_instances(res.cloud.leaf_id, t_leaf, threshold=0.5)
    wrong, cut, total = tree_share(res.flow_data, t_plant, t_leaf)
    off_plant = wrong_plant(res, t_plant, m, plant_of)
    again: dict[str, tuple[float, float]] = {}
    if true_shares:
        for key, given in (("own share-out", False), ("true share-out", True)):
            mm = match_instances(resegment(res.flow_data, t_plant, true_shares=given), t_leaf, threshold=0.5)
            again[key] = (mm.recall, mm.precision)
    return {
        "again": again,
        "wrong_plant": off_plant,
        "n_matched": len(m.pairs),
        "name": spec.name,
        "recall": m.recall,
        "precision": m.precision,
        "n_true": m.n_true,
        "fates": fates,
        "area": area,
        "total_area": float(truth["total_leaf_area_m2"]),
        "tree_wrong": wrong,
        "tree_cut": cut,
        "tree_total": total,
    }


def main(argv: list[str] | None = None) -> int:
    from laiflow.synth.families import family_scenes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="test-field")
    ap.add_argument("--scene", nargs="*", default=None, help="scene names (default: every scene of the family)")
    ap.add_argument("--verbose", action="store_true", help="one line per unmatched true leaf")
    ap.add_argument("--set", action="append", default=None, help="stage parameter override, as laiflow run --set")
    ap.add_argument(
        "--true-shares", action="store_true", help="also segment again with the points shared out by true plant"
    )
    a = ap.parse_args(argv)
    specs = [s for s in family_scenes(a.family) if not a.scene or s.name in a.scene]
    for spec in specs:
        r = run_scene(spec, true_shares=a.true_shares, overrides=a.set)
        print(
            f"{r['name']}: recall {100 * r['recall']:.1f} %, precision {100 * r['precision']:.1f} %, "
            f"{len(r['fates'])} of {r['n_true']} true leaves unmatched; true leaf points in another plant's "
            f"skeleton tree {100 * r['tree_wrong'] / max(r['tree_total'], 1):.1f} %, outside their leaf's main "
            f"tree (cut) {100 * r['tree_cut'] / max(r['tree_total'], 1):.1f} %; matched leaves on another "
            f"plant {r['wrong_plant']} of {r['n_matched']}"
        )
        count, share = Counter(r["fates"].values()), Counter()
        for t, f in r["fates"].items():
            share[f] += r["area"].get(t, 0.0) / r["total_area"]
        for f, k in count.most_common():
            print(f"  {f:20s} {k:3d} leaves  {100 * share[f]:5.1f} % of the true leaf area")
        for key, (rec, prec) in r["again"].items():
            print(f"  skeleton + SKF again, {key}: recall {100 * rec:.1f} %, precision {100 * prec:.1f} %")
        if a.verbose:
            for t, f in sorted(r["fates"].items()):
                print(f"    leaf {t}: {f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
