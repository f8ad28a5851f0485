"""Leaf-instance recall and precision of SKF segmentation on the real Label3DMaize clouds.

Usage::

    .venv/bin/python benchmarks/segmentation_real.py [--data DIR] [--set multiview|handheld|all]

Each file (``x y z label``; label 1 stem, 2..N organs) is treated as one plant
cluster: no ground removal, the stem base is found by
:func:`laiflow.geometry.plants.stems.find_stems` (its lowest compact column), the
skeleton is rooted there and :func:`laiflow.geometry.segment.leaves.segment_leaves`
splits it. A predicted leaf matches a true organ (label >= 2) at IoU >= 0.5.

Units are the files' own, so the metric parameters of ``find_stems`` are given
relative to the plant's height H (stem at most 0.08 H wide, column at least
0.05 H long, searched in the lower half); everything else follows the
measured point spacing. Up: the multiview clouds stand along +z (their README
says +-z; the stem sits at low z in all twelve). The handheld clouds are
tilted: up is taken from the principal axis of the stem label, oriented
towards the leaves -- this uses the truth for orientation only, and says so
in the output. The organ labels include the pot or soil disc in some
multiview files; it is counted like any organ.

The Label3DMaize data are GPL-3.0: they are read in place, never copied.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from laiflow.evaluate import match_instances
from laiflow.geometry.plants.stems import find_stems
from laiflow.geometry.segment.leaves import segment_leaves
from laiflow.geometry.skeleton.level_sets import build_skeleton

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "label3dmaize"


def estimate_up(points: np.ndarray, labels: np.ndarray, kind: str) -> tuple[np.ndarray, str]:
    """Up vector of a file and how it was obtained."""
    if kind == "multiview":
        return np.array([0.0, 0.0, 1.0]), "+z"
    stem = points[labels == 1]
    c = stem.mean(axis=0)
    v = np.linalg.svd(stem - c, full_matrices=False)[2][0]
    if (points[labels >= 2].mean(axis=0) - c) @ v < 0:
        v = -v
    return v, "stem-label axis (truth)"


def run_file(path: Path, kind: str) -> dict:
    """Segment one file and score it."""
    raw = np.loadtxt(path)
    pts, lab = raw[:, :3] - raw[:, :3].mean(axis=0), raw[:, 3].astype(np.int64)
    t0 = time.perf_counter()
    d, _ = cKDTree(pts).query(pts, k=2, workers=-1)
    spacing = float(np.median(d[:, 1]))
    up, how = estimate_up(pts, lab, kind)
    h = pts @ up
    offset = -float(h.min())
    height = float(np.ptp(h))
    stems = find_stems(
        pts,
        up=up,
        offset=offset,
        spacing=spacing,
        max_diameter=0.08 * height,
        min_length=0.05 * height,
        search_height=0.5 * height,
    )
    # one plant per file: keep its longest stem column
    stems = sorted(stems, key=lambda s: s.height - float(s.foot @ up + offset))[-1:]
    sk = build_skeleton(pts, up=up, offset=offset, spacing=spacing, roots=[s.foot for s in stems] or None)
    seg = segment_leaves(pts, sk, up=up, offset=offset, spacing=spacing)
    seconds = time.perf_counter() - t0
    truth = np.where(lab >= 2, lab, -1)
    m = match_instances(seg.leaf, truth, threshold=0.5)
    sc = {"n_true": m.n_true, "n_pred": m.n_pred, "matched": len(m.pairs), "recall": m.recall, "precision": m.precision}
    stem_true = lab == 1
    stem_iou = float((seg.stem & stem_true).sum() / max((seg.stem | stem_true).sum(), 1))
    return {
        **sc,
        "file": path.name,
        "n": len(pts),
        "stems": len(stems),
        "up": how,
        "stem_iou": stem_iou,
        "seconds": seconds,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the label3dmaize folder")
    ap.add_argument("--set", choices=["multiview", "handheld", "all"], default="all")
    args = ap.parse_args(argv)
    sets = {"multiview": ["multiview"], "handheld": ["handheld-scanner"], "all": ["multiview", "handheld-scanner"]}
    if not args.data.is_dir():
        print(f"no data at {args.data}; pass --data", file=sys.stderr)
        return 2
    print(
        f"{'file':28s} {'points':>7s} {'true':>5s} {'pred':>5s} {'match':>5s} "
        f"{'recall':>6s} {'prec':>6s} {'stemIoU':>7s} {'sec':>5s}  up"
    )
    for sub in sets[args.set]:
        tot = {"n_true": 0, "n_pred": 0, "matched": 0}
        kind = "multiview" if sub == "multiview" else "handheld"
        for f in sorted((args.data / sub).glob("*.txt")):
            r = run_file(f, kind)
            print(
                f"{r['file']:28s} {r['n']:7d} {r['n_true']:5d} {r['n_pred']:5d} {r['matched']:5d} "
                f"{r['recall']:6.2f} {r['precision']:6.2f} {r['stem_iou']:7.2f} {r['seconds']:5.1f}  {r['up']}"
            )
            tot["n_true"] += r["n_true"]
            tot["n_pred"] += r["n_pred"]
            tot["matched"] += r["matched"]
        if tot["n_true"]:
            print(
                f"{sub}: leaf-instance recall {tot['matched'] / tot['n_true']:.3f}, "
                f"precision {tot['matched'] / max(tot['n_pred'], 1):.3f} "
                f"({tot['matched']}/{tot['n_true']} true organs, {tot['n_pred']} predicted)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
