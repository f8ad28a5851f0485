"""Leaf segmentation of one cluster from its skeleton: SKF midribs become leaves (Section III-B).

:func:`segment_leaves` runs :func:`laiflow.geometry.segment.skf.skf_midribs` from the
skeleton's endpoints (the stem is a barrier), turns the trajectories into
leaves, gives leaf bases caught in stem level sets back to their leaves
(:func:`laiflow.geometry.segment.trunk.stem_cylinder`), and joins fragments whose
midribs continue each other (:mod:`laiflow.geometry.segment.fragments`).
References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.checks import as_points, check_up
from laiflow.geometry._core.graph import graph_components
from laiflow.geometry.segment.fragments import merge_fragments
from laiflow.geometry.segment.skf import Midrib, SkfParams, skf_midribs
from laiflow.geometry.segment.trunk import TrunkRules, stem_cylinder, trunk_nodes
from laiflow.geometry.skeleton.level_sets import Skeleton

__all__ = ["LeafRules", "Segmentation", "segment_leaves"]

logger = logging.getLogger(__name__)

#: Longest leaf, in heights of its plant (its skeleton tree's top above its root), that step 6
#: joins fragments into: 1.5. The tune scenes' (exp1-6, seeds 0-4) and the seed-29 field plots'
#: longest true leaves are 1.33-1.37 times their plant's height (young plants' arching leaves);
#: joins past it put two leaves end to end (a leaf of one plant whose tip reaches the next
#: plant's stem, in line with a leaf leaving it: 0.86-1.1 m "leaves" on the 30-plant plot).
#: ``traits.plant`` warns on a leaf longer than this (``leaf_longer_than_plant``).
MAX_LEAF_TO_HEIGHT = 1.5


@dataclass(frozen=True)
class Segmentation:
    """Leaves of one cluster.

    Attributes
    ----------
    leaf : (N,) ndarray of int32
        Leaf index of every point, -1 for stem and unassigned points.
    stem : (N,) ndarray of bool
        Points of the stem (trunk and top whorl).
    midribs : list of (K, 3) ndarray of float
        One midrib per leaf index, ordered tip to base (input unit).
    node_leaf : (M,) ndarray of int32
        Leaf of every skeleton node (-1 stem / none).
    stem_nodes : (M,) ndarray of bool
        Skeleton nodes of the stem.
    """

    leaf: np.ndarray
    stem: np.ndarray
    midribs: list
    node_leaf: np.ndarray
    stem_nodes: np.ndarray

    @property
    def n_leaves(self) -> int:
        """Number of leaves found."""
        return len(self.midribs)


@dataclass(frozen=True)
class LeafRules:
    """How :func:`segment_leaves` turns SKF trajectories into leaves (its steps 3-7).

    The field defaults are the only copy: the ``segment.skf`` stage's parameters default
    to these.

    Attributes
    ----------
    min_leaf_length : float
        Shortest leaf midrib, node spacings.
    min_free_leaf_length : float
        Node spacings a trajectory ending away from the stem must span to be
        a leaf of its own (only where a stem was found).
    stem_reach : float
        Node spacings from the stem within which a trajectory's base end
        counts as leaving the stem.
    rounds : int
        SKF rounds (step 3); 1 is the paper's single pass from the endpoints.
        The second round lifted synthetic exp1-6 leaf recall/precision from
        .933/.933 to .961/.954 (merging with leaf-width tolerances, step 6).
    leaf_base_reach : float
        Points of stem nodes outside the stem cylinder join the nearest leaf point
        within this many skeleton bin widths (the leaf bases the level sets cut with
        the stem). 1.5 against 1 moved the mean total-area error on synthetic exp1-6
        from 3.2 to 2.9 % (seeds 0-4) and the LAI error from 4.0-5.5 to 3.7-5.0 %;
        on held-out seeds 5-9 the total from 3.8 to 3.4 % (exp4-6). Leaf bases inside
        the cylinder stay stem: the largest loss left on single plants.
    merge : bool
        Join leaf fragments whose midribs continue each other
        (:func:`laiflow.geometry.segment.fragments.merge_fragments`).
    max_stub_length : float
        Step 7, node spacings (and nodes); 0 keeps every stub. Holes in a leaf
        can leave pieces of it a few nodes long that no continuation joins.
        Re-chosen on ``tune`` (exp1-6 x seeds 0-4, ``benchmarks/skf_tune.py``):
        0, 3, 6 and 9 give identical leaf recall, precision and total area on
        all 30 scenes (97.1 / 97.5 %, 2.25 %: the step changes nothing there,
        their stubs leave the stem), so the current value 6 is kept on the tie.
        (It was first set on Label3DMaize, which may not choose constants; tune
        does not support it over 0 either.)
    length_cap : bool
        Step 6 joins no fragments into a leaf longer than ``MAX_LEAF_TO_HEIGHT`` times
        its plant's height (:func:`_longest_leaves`): past it the pieces are two leaves
        end to end, e.g. a leaf of one plant whose tip reaches the next plant's stem in
        line with a leaf leaving it (issues 28/29).
    arms_at_stem : bool
        Step 5's free leaves (a piece no trajectory claimed, leaving the stem) are one
        leaf per arm that branches off within ``stem_reach + 1`` node spacings of the stem
        and spans ``min_free_leaf_length`` (:func:`_arms_at_the_stem`): the top two leaves
        leaving a stem whose trunk ends below them came out as one "leaf" 2.3 m long on the
        200-plant plot (their junction 2.8 node spacings from the trunk).
    """

    min_leaf_length: float = 3.0
    min_free_leaf_length: float = 8.0
    stem_reach: float = 2.0
    rounds: int = 2
    leaf_base_reach: float = 1.5
    merge: bool = True
    max_stub_length: float = 6.0
    length_cap: bool = True
    arms_at_stem: bool = True

    def __post_init__(self) -> None:
        if int(self.rounds) < 1:
            raise UsageError(f"rounds must be at least 1 (1 is the paper's single SKF pass), got {self.rounds}")


def _node_graph(sk: Skeleton, keep: np.ndarray) -> sparse.csr_matrix:
    e = sk.edges
    e = e[keep[e[:, 0]] & keep[e[:, 1]]] if len(e) else e
    w = np.linalg.norm(sk.nodes[e[:, 0]] - sk.nodes[e[:, 1]], axis=1) + 1e-12 if len(e) else np.zeros(0)
    m = sk.n_nodes
    g = sparse.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(m, m)).tocsr() if len(e) else sparse.csr_matrix((m, m))
    return g.maximum(g.T).tocsr()


def _spread(sk: Skeleton, node_label: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """Give unlabelled usable nodes the label of the nearest labelled node along the skeleton."""
    src = np.flatnonzero((node_label >= 0) & usable)
    todo = usable & (node_label < 0)
    if len(src) == 0 or not todo.any():
        return node_label
    _, _, origin = dijkstra(
        _node_graph(sk, usable), directed=False, indices=src, return_predecessors=True, min_only=True
    )
    out = node_label.copy()
    hit = todo & (origin >= 0)
    out[hit] = node_label[origin[hit]]
    return out


def _contested_points(
    pts: np.ndarray,
    sk: Skeleton,
    mids: list[Midrib],
    owners: dict[int, list[int]],
    leaf_of_mid: dict[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """Split the points of nodes on several leaf midribs by their nearest local midrib segment."""
    rows, labs = [], []
    order = np.argsort(sk.point_node, kind="stable")
    starts = np.searchsorted(sk.point_node[order], np.arange(sk.n_nodes + 1))
    for node, mlist in owners.items():
        if len(mlist) < 2:
            continue
        members = order[starts[node] : starts[node + 1]]
        if len(members) == 0:
            continue
        p = pts[members]
        dists = []
        for mi in mlist:
            path = mids[mi].nodes
            k = int(np.flatnonzero(path == node)[0])
            a = sk.nodes[path[max(k - 1, 0)]]
            b = sk.nodes[path[min(k + 1, len(path) - 1)]]
            dists.append(_seg_dist(p, a, b))
        best = np.argmin(np.stack(dists, axis=1), axis=1)
        rows.append(members)
        labs.append(np.array([leaf_of_mid[mlist[j]] for j in best], dtype=np.int64))
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(rows), np.concatenate(labs)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = float(ab @ ab)
    t = np.clip((p - a) @ ab / den, 0.0, 1.0) if den > 0 else np.zeros(len(p))
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _claim(
    sk: Skeleton,
    mids: list[Midrib],
    which: range,
    node_leaf: np.ndarray,
    owners: dict[int, list[int]],
    leaf_of_mid: dict[int, int],
    leaf_mid: list[np.ndarray],
    stem_tree: cKDTree | None,
    *,
    min_leaf_length: float,
    min_free_leaf_length: float,
    stem_reach: float,
    loops: bool = False,
) -> None:
    """Trajectories ``which`` claim nodes longest first (in place); see :func:`segment_leaves`, Notes, step 3.

    With ``loops``, a trajectory whose two ends both touch one leaf is skipped: it
    runs along the far side of a hole in that leaf (its nodes join the leaf later).
    """
    ns = sk.node_spacing
    order = sorted(which, key=lambda i: (-round(mids[i].length / ns, 6), *np.round(mids[i].points[0] / ns, 6)))
    for i in order:
        md = mids[i]
        free = node_leaf[md.nodes] < 0
        n_new = free.sum() - 1
        if n_new < min_leaf_length:
            continue
        if stem_tree is not None and n_new < min_free_leaf_length:
            # a short trajectory is a leaf of its own only where it leaves the stem; elsewhere it is
            # a piece of a leaf cut off by a crossing leaf and its nodes join their neighbours
            if not np.isfinite(stem_tree.query(sk.nodes[md.nodes[-1]], distance_upper_bound=stem_reach * ns)[0]):
                continue
        if loops and _touches_one_leaf_at_both_ends(sk, md.nodes, node_leaf):
            continue
        lid = len(leaf_mid)
        leaf_of_mid[i] = lid
        leaf_mid.append(md.points)
        node_leaf[md.nodes[free]] = lid
        for nd in md.nodes.tolist():
            owners.setdefault(nd, []).append(i)


def _touches_one_leaf_at_both_ends(sk: Skeleton, path: np.ndarray, node_leaf: np.ndarray) -> bool:
    on = set(path.tolist())

    def touching(node: int) -> set[int]:
        return {int(node_leaf[n]) for n in sk.neighbours(node).tolist() if n not in on and node_leaf[n] >= 0}

    return bool(touching(int(path[0])) & touching(int(path[-1])))


def _leaf_half_widths(sk: Skeleton, node_leaf: np.ndarray, n_leaf: int) -> np.ndarray:
    """Median radius of the skeleton nodes of every leaf (its half-width across; 0 for a leaf without nodes)."""
    out = np.zeros(n_leaf)
    ok = np.flatnonzero((node_leaf >= 0) & (node_leaf < n_leaf))
    if not len(ok):
        return out
    order = ok[np.argsort(node_leaf[ok], kind="stable")]
    bounds = np.searchsorted(node_leaf[order], np.arange(n_leaf + 1))
    for i in range(n_leaf):
        r = sk.node_radius[order[bounds[i] : bounds[i + 1]]]
        out[i] = float(np.median(r)) if len(r) else 0.0
    return out


def _loose_ends(sk: Skeleton, free: np.ndarray) -> np.ndarray:
    """Nodes of ``free`` with at most one neighbour in ``free`` (ends of the unclaimed pieces)."""
    e = sk.edges
    e = e[free[e[:, 0]] & free[e[:, 1]]] if len(e) else e
    deg = np.bincount(e.ravel(), minlength=sk.n_nodes) if len(e) else np.zeros(sk.n_nodes, dtype=np.int64)
    return np.flatnonzero(free & (deg <= 1))


def segment_leaves(
    points: np.ndarray,
    skeleton: Skeleton,
    *,
    up: np.ndarray,
    offset: float,
    spacing: float,
    skf_params: SkfParams | None = None,
    trunk_rules: TrunkRules | None = None,
    leaf_rules: LeafRules | None = None,
) -> Segmentation:
    """Split one cluster into leaves and stem with SKF (Zermas et al. 2017, Section III-B).

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The points the skeleton was built from (same rows, same unit).
    skeleton : Skeleton
        Their skeleton (:func:`~laiflow.geometry.skeleton.level_sets.build_skeleton`).
    up : (3,) array_like of float
        Soil normal pointing to the plants.
    offset : float
        Plane offset (height = ``points @ up + offset``), unit of ``points``.
    spacing : float
        Point spacing, unit of ``points``; only checked here.
    d_threshold, sigma, alpha : float
        SKF parameters, node spacings (:func:`~laiflow.geometry.segment.skf.skf_midribs`).
    min_leaf_length : float
        Shortest leaf midrib, node spacings.
    find_stem : bool
        Look for a stem climbing from the roots (False: every root is a leaf end).
    max_stem_tilt : float
        Largest tilt of the trunk from ``up``, degrees.
    min_stem_rise : float
        A trunk rising less than this many node spacings is no stem.
    merge : bool
        Join leaf fragments whose midribs continue each other (step 6).
    max_skip : int
        Nodes a trajectory may coast across without a measurement passing
        Eq. 6; 0 is the paper's rule.
    min_free_leaf_length : float
        Node spacings a trajectory ending away from the stem must span to be
        a leaf of its own (only where a stem was found).
    stem_reach : float
        Node spacings from the stem within which a trajectory's base end
        counts as leaving the stem.
    rounds : int
        SKF rounds (step 3); 1 is the paper's single pass from the endpoints.
    leaf_base_reach : float
        Points of stem nodes outside the stem cylinder join the nearest leaf point
        within this many skeleton bin widths (the leaf bases the level sets cut with
        the stem); farther ones stay stem.
    stem_top_offset : float
        The trunk ends below its top run of nodes lying farther than this many
        median trunk half-widths from the axis of the trunk below them (the top leaf
        leaving the stem's top; ``top_offset`` of
        :func:`~laiflow.geometry.segment.trunk.trunk_nodes`); 0 keeps the whole climb.
    max_stub_length : float
        Step 7, node spacings (and nodes); 0 keeps every stub.

    Returns
    -------
    Segmentation

    Notes
    -----
    1. The stem is the near-vertical trunk climbed from each root
       (:func:`~laiflow.geometry.segment.trunk.trunk_nodes`), up through the top whorl.
    2. SKF runs from every endpoint that is not stem; stem nodes stop it.
    3. Trajectories are taken longest first; each claims the nodes no earlier
       one holds and is a leaf if that new part spans at least
       ``min_leaf_length`` node spacings (so duplicates and stubs are not
       leaves, and a cluster holding one leaf stays whole). Where a stem was
       found, a new part shorter than ``min_free_leaf_length`` is a leaf only
       if the trajectory ends within ``stem_reach`` node spacings of the stem
       (a short leaf leaving it); elsewhere it is a piece of a leaf cut off by
       a crossing leaf, and its nodes join their neighbours in step 5.
       Up to ``rounds - 1`` more rounds run SKF again from the loose ends of
       the nodes no leaf holds (a leaf's base between the stem and a crossing
       where its tip's trajectory stopped), the claimed nodes now barriers; a
       trajectory whose two ends touch one leaf runs along the far side of a
       hole in it and claims nothing.
    4. Points of a node on several leaf midribs go to the leaf whose local
       midrib segment is nearest.
    5. Where a stem was found, a connected piece of nodes no trajectory claimed
       that spans ``min_free_leaf_length`` node spacings, reaches within
       ``stem_reach`` of the stem and borders at most one leaf is a leaf of its
       own: one leaving the stem whose trajectories all stopped within a few
       nodes (:func:`_free_leaves`); one per arm, where a second arm spanning as
       much branches off it at the stem (``arms_at_stem``). Other nodes on no midrib join the nearest
       leaf along the skeleton without crossing the stem. Each connected group of the remaining nodes (stem
       nodes excluded) is one leaf if it spans ``min_leaf_length`` node
       spacings (a leaf SKF found no trajectory on, e.g. one hanging off the
       stem), else it joins the stem. Points of stem nodes outside the stem
       cylinder (:func:`~laiflow.geometry.segment.trunk.stem_cylinder`) join the
       nearest leaf point within ``leaf_base_reach`` bin widths.
    6. With ``merge``, fragments whose midribs continue each other join
       (:func:`~laiflow.geometry.segment.fragments.merge_fragments`), never
       into a leaf longer than ``MAX_LEAF_TO_HEIGHT`` times its plant's height
       (``length_cap``).
    7. A leaf whose midrib is shorter than ``max_stub_length`` node spacings
       and which holds fewer nodes than that, with both midrib ends more than
       ``stem_reach + 1`` node spacings from the stem (or in a cluster with no
       stem), and whose skeleton nodes border those of one other leaf only, is
       a piece of that leaf and takes its label.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The points the skeleton was built from (same rows, same unit).
    skeleton : Skeleton
    up : (3,) array_like of float
        Soil normal pointing to the plants.
    offset : float
        Plane offset (height = ``points @ up + offset``).
    spacing : float
        Point spacing (unit of ``points``); only checked here.
    skf_params : SkfParams, optional
        The filter and its gate (:func:`skf_midribs`; default the paper's).
    trunk_rules : TrunkRules, optional
        How the stem is found (step 1; default ``TrunkRules()``).
    leaf_rules : LeafRules, optional
        How trajectories become leaves (steps 3-7; default ``LeafRules()``).

    The defaults were measured on synthetic and Label3DMaize clouds
    (``docs/method.md``, SKF).

    Examples
    --------
    A straight strip, 30 cm by 3 cm, is one leaf (no stem climbs from its root):

    >>> from laiflow.geometry.skeleton.level_sets import build_skeleton
    >>> x, y = np.meshgrid(np.arange(0, 0.3, 0.005), np.arange(0, 0.03, 0.005))
    >>> strip = np.c_[x.ravel(), y.ravel(), 0.2 * x.ravel()]
    >>> up = np.array([0.0, 0.0, 1.0])
    >>> sk = build_skeleton(strip, up=up, offset=0.0, spacing=0.005)
    >>> seg = segment_leaves(strip, sk, up=up, offset=0.0, spacing=0.005)
    >>> seg.n_leaves, int((seg.leaf == 0).sum()) == len(strip), int(seg.stem.sum())
    (1, True, 0)
    """
    pts = as_points(points)
    u = check_up(up)
    sk = skeleton
    if len(pts) != len(sk.point_node):
        raise InputError(
            f"points have {len(pts)} rows but the skeleton was built from {len(sk.point_node)}; pass the same points"
        )
    if not (np.isfinite(spacing) and spacing > 0):
        raise UsageError(f"spacing must be positive, got {spacing}")
    kf = SkfParams() if skf_params is None else skf_params
    tr = TrunkRules() if trunk_rules is None else trunk_rules
    lr = LeafRules() if leaf_rules is None else leaf_rules
    m, ns = sk.n_nodes, sk.node_spacing
    trunk = (
        trunk_nodes(sk, up=u, max_tilt=tr.max_stem_tilt, min_rise=tr.min_stem_rise * ns, top_offset=tr.stem_top_offset)
        if tr.find_stem
        else np.zeros(m, dtype=bool)
    )
    stem_nodes = trunk.copy()
    deg = sk.degree
    node_leaf = np.full(m, -1, dtype=np.int64)
    owners: dict[int, list[int]] = {}
    leaf_of_mid: dict[int, int] = {}
    leaf_mid: list[np.ndarray] = []
    mids: list[Midrib] = []
    stem_tree = cKDTree(sk.nodes[stem_nodes]) if stem_nodes.any() else None
    starts = np.flatnonzero((deg == 1) & ~stem_nodes)
    for r in range(int(lr.rounds)):
        barrier = stem_nodes | (node_leaf >= 0)
        new = skf_midribs(sk, params=kf, starts=starts, barrier=barrier)
        first = len(mids)
        mids.extend(new)
        _claim(
            sk,
            mids,
            range(first, len(mids)),
            node_leaf,
            owners,
            leaf_of_mid,
            leaf_mid,
            stem_tree,
            min_leaf_length=lr.min_leaf_length,
            min_free_leaf_length=lr.min_free_leaf_length,
            stem_reach=lr.stem_reach,
            loops=r > 0,
        )
        # the next round starts from the ends of what no leaf holds yet (pieces beyond a crossing)
        starts = _loose_ends(sk, ~stem_nodes & (node_leaf < 0))
        if not len(starts):
            break
    owners = {nd: [i for i in ms if i in leaf_of_mid] for nd, ms in owners.items()}
    if stem_tree is not None:
        node_leaf, leaf_mid = _free_leaves(
            sk,
            node_leaf,
            ~stem_nodes & (node_leaf < 0),
            leaf_mid,
            stem_tree,
            lr.min_free_leaf_length,
            lr.stem_reach,
            split_arms=lr.arms_at_stem,
        )

    usable = ~stem_nodes
    node_leaf = _spread(sk, node_label=node_leaf, usable=usable)
    # what no leaf reaches without crossing the stem is stem (if there is one)
    orphan = usable & (node_leaf < 0)
    if orphan.any():
        node_leaf, leaf_mid = _orphan_leaves(sk, node_leaf, orphan, leaf_mid, lr.min_leaf_length * ns)
        orphan &= node_leaf < 0
    if stem_nodes.any() and orphan.any():
        lab = np.where(stem_nodes, 0, -1)
        lab = _spread(sk, node_label=lab, usable=np.ones(m, dtype=bool))
        stem_nodes = stem_nodes | (orphan & (lab == 0))

    leaf = node_leaf[sk.point_node]
    rows, labs = _contested_points(pts, sk, mids, owners, leaf_of_mid)
    leaf[rows] = labs
    stem = stem_nodes[sk.point_node]
    if stem.any():
        leaf, stem = _leaf_bases_off_the_stem(pts, sk, trunk, stem_nodes, leaf, stem, u, reach=lr.leaf_base_reach)
    leaf[stem] = -1
    if lr.merge:
        half = _leaf_half_widths(sk, node_leaf, len(leaf_mid))
        longest = _longest_leaves(sk, node_leaf, len(leaf_mid), trunk, u, offset) if lr.length_cap else None
        leaf, leaf_mid, remap = merge_fragments(
            pts, leaf, leaf_mid, sk.point_geodesic, node_spacing=ns, half_widths=half, max_lengths=longest
        )
        node_leaf = np.where(node_leaf >= 0, np.r_[remap, -1][node_leaf], -1)
    if lr.max_stub_length > 0:
        leaf, leaf_mid, node_leaf = absorb_stubs(
            sk, leaf, leaf_mid, node_leaf, stem_nodes, max_length=lr.max_stub_length, stem_clearance=lr.stem_reach + 1.0
        )
    leaf, leaf_mid, node_leaf = _canonical_order(pts, u, leaf, leaf_mid, node_leaf)
    logger.debug("segment_leaves: %d nodes, %d trajectories, %d leaves", m, len(mids), len(leaf_mid))
    return Segmentation(
        leaf=leaf.astype(np.int32),
        stem=stem,
        midribs=leaf_mid,
        node_leaf=node_leaf.astype(np.int32),
        stem_nodes=stem_nodes,
    )


def _longest_leaves(
    sk: Skeleton, node_leaf: np.ndarray, n_leaf: int, trunk: np.ndarray, up: np.ndarray, offset: float
) -> np.ndarray:
    """Longest leaf each leaf index may be part of: ``MAX_LEAF_TO_HEIGHT`` times its plant's height.

    A leaf's plant is the skeleton tree holding most of its nodes; the plant's height is its tree's
    top above its root. Trees with no trunk (no stem climbed from their root) set no limit.
    """
    out = np.full(n_leaf, np.inf)
    n_root = len(sk.root_nodes)
    if not trunk.any() or n_leaf == 0 or n_root == 0:
        return out
    h = sk.nodes @ up + offset
    top = np.full(n_root, -np.inf)
    np.maximum.at(top, sk.node_root, h)
    height = top - h[sk.root_nodes]
    has_stem = np.bincount(sk.node_root[trunk], minlength=n_root) > 0
    ok = np.flatnonzero((node_leaf >= 0) & (node_leaf < n_leaf))
    votes = np.zeros((n_leaf, n_root), dtype=np.int64)
    np.add.at(votes, (node_leaf[ok], sk.node_root[ok]), 1)
    tree = votes.argmax(axis=1)
    mine = (votes.sum(axis=1) > 0) & has_stem[tree] & (height[tree] > 0)
    out[mine] = MAX_LEAF_TO_HEIGHT * height[tree[mine]]
    return out


def _leaf_bases_off_the_stem(
    pts: np.ndarray,
    sk: Skeleton,
    trunk: np.ndarray,
    stem_nodes: np.ndarray,
    leaf: np.ndarray,
    stem: np.ndarray,
    up: np.ndarray,
    reach: float = 1.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Points of stem nodes outside the stem cylinder join the nearest leaf point.

    Stem nodes are level sets: where a leaf leaves the stem they hold its base
    too. Only points within the stem cylinder (:func:`stem_cylinder`) stay
    stem; the others take the leaf of the nearest leaf point within ``reach``
    bin widths (else they stay stem: the whorl's tip, no leaf near).
    """
    leaf, stem = leaf.copy(), stem.copy()
    if not trunk.any():
        return leaf, stem
    wall = stem_cylinder(pts, sk, trunk, up=up, members=stem_nodes)
    off = np.flatnonzero(stem & ~wall)
    has = np.flatnonzero((leaf >= 0) & ~stem)
    if not len(off) or not len(has):
        return leaf, stem
    d, j = cKDTree(pts[has]).query(pts[off], distance_upper_bound=reach * sk.bin_width, workers=-1)
    hit = np.isfinite(d)
    leaf[off[hit]] = leaf[has[j[hit]]]
    stem[off[hit]] = False
    return leaf, stem


def _orphan_leaves(
    sk: Skeleton,
    node_leaf: np.ndarray,
    orphan: np.ndarray,
    leaf_mid: list[np.ndarray],
    min_len: float,
    accept: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    split: Callable[[np.ndarray], list[np.ndarray]] | None = None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Connected groups of orphan (non-stem, unlabelled) nodes: one leaf each if long enough.

    ``accept(nodes, node_leaf)``, if given, must also hold for a group to become a leaf;
    ``split(nodes)``, if given, cuts an accepted group into the leaves it holds.
    """
    from scipy.sparse.csgraph import connected_components

    if not orphan.any():
        return node_leaf, leaf_mid
    _, comp = connected_components(_node_graph(sk, orphan), directed=False)
    node_leaf = node_leaf.copy()
    leaf_mid = list(leaf_mid)
    for c in np.unique(comp[orphan]):
        nodes = np.flatnonzero(orphan & (comp == c))
        pos = sk.nodes[nodes]
        if np.ptp(pos, axis=0).max() < min_len or (accept is not None and not accept(nodes, node_leaf)):
            continue
        for part in [nodes] if split is None else split(nodes):
            node_leaf[part] = len(leaf_mid)
            leaf_mid.append(sk.nodes[part][np.argsort(-sk.node_geodesic[part], kind="stable")])
    return node_leaf, leaf_mid


def _arms_at_the_stem(sk: Skeleton, nodes: np.ndarray, at_stem: np.ndarray, min_len: float) -> list[np.ndarray]:
    """A piece of skeleton nodes as one leaf per arm leaving the stem.

    A leaf is one strip from its base to its tip. The piece's main arm is the path from its
    node nearest the root (least geodesic) to the node farthest from it along the piece; what
    is left of the piece, in connected bits, stays with it, except a bit that spans
    ``min_len`` and branches off the main arm at a node of ``at_stem`` (within reach of the
    stem): a second leaf leaving the stem at the same place (two leaves at one node, or the
    top two leaves where the trunk ends), which is split off, and split again the same way.
    """
    from scipy.sparse.csgraph import connected_components

    if len(nodes) < 3:
        return [nodes]
    inside = np.zeros(sk.n_nodes, dtype=bool)
    inside[nodes] = True
    g = _node_graph(sk, inside)[nodes][:, nodes]
    start = int(np.argmin(sk.node_geodesic[nodes]))
    dist, pred = dijkstra(g, directed=False, indices=start, return_predecessors=True)
    far = int(np.argmax(np.where(np.isfinite(dist), dist, -1.0)))
    arm = np.zeros(len(nodes), dtype=bool)
    k = far
    while k >= 0:
        arm[k] = True
        k = int(pred[k])
    rest = ~arm
    if not rest.any():
        return [nodes]
    keep = np.flatnonzero(rest)
    _, comp = connected_components(g[keep][:, keep], directed=False)
    coo = g.tocoo()
    main, parts = arm.copy(), []
    for c in np.unique(comp):
        bit = keep[comp == c]
        mine = np.zeros(len(nodes), dtype=bool)
        mine[bit] = True
        joints = coo.col[mine[coo.row] & arm[coo.col]]
        branches_at_stem = bool(at_stem[nodes[joints]].any()) if len(joints) else False
        if branches_at_stem and np.ptp(sk.nodes[nodes[bit]], axis=0).max() >= min_len:
            parts.extend(_arms_at_the_stem(sk, nodes[bit], at_stem, min_len))
        else:
            main[bit] = True
    return [nodes[main], *parts]


def _free_leaves(
    sk: Skeleton,
    node_leaf: np.ndarray,
    free: np.ndarray,
    leaf_mid: list[np.ndarray],
    stem_tree: cKDTree,
    min_length: float,
    reach: float,
    split_arms: bool = True,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Unclaimed pieces that leave the stem and span ``min_length`` node spacings: one leaf each.

    After the SKF rounds, a connected piece of nodes no trajectory claimed is a leaf whose
    trajectories all stopped within a few nodes (wobbling centroids near a sparse tip or where
    another leaf touches it) when it reaches within ``reach`` node spacings of the stem and
    spans ``min_length`` (the bar of a trajectory's new part, step 3): a leaf leaving the stem.
    Spread to the nearest leaf along the skeleton instead (step 5), its nodes went whole to a
    leaf it touches. A shorter piece, or one away from the stem (a piece of a leaf beyond a
    crossing), joins its neighbours as before; so does one bordering several leaves (where
    their bases meet, a junction: its nodes are theirs).
    """
    ns = sk.node_spacing

    # at the stem within reach; a second arm branches off at the stem within one node spacing more (the
    # clearance of step 7). One query to the larger bound (cKDTree keeps distances strictly below it)
    cand = np.flatnonzero(free)
    d = stem_tree.query(sk.nodes[cand], distance_upper_bound=(reach + 1.0) * ns)[0]
    at_stem, branch = np.zeros(sk.n_nodes, dtype=bool), np.zeros(sk.n_nodes, dtype=bool)
    at_stem[cand], branch[cand] = d < reach * ns, np.isfinite(d)

    def leaves_the_stem(nodes: np.ndarray, labels: np.ndarray) -> bool:
        return bool(at_stem[nodes].any()) and len(_bordering(sk, nodes, labels)) <= 1

    def arms(nodes: np.ndarray) -> list[np.ndarray]:
        return _arms_at_the_stem(sk, nodes, branch, min_length * ns)

    return _orphan_leaves(
        sk, node_leaf, free, leaf_mid, min_length * ns, accept=leaves_the_stem, split=arms if split_arms else None
    )


def _bordering(sk: Skeleton, nodes: np.ndarray, node_leaf: np.ndarray) -> set[int]:
    """Leaves holding a skeleton neighbour of ``nodes`` outside them."""
    e = sk.edges
    if not len(e):
        return set()
    inside = np.zeros(sk.n_nodes, dtype=bool)
    inside[nodes] = True
    cut = inside[e[:, 0]] ^ inside[e[:, 1]]
    out = np.where(inside[e[cut, 0]], e[cut, 1], e[cut, 0])
    lab = node_leaf[out]
    return set(lab[lab >= 0].tolist())


def absorb_stubs(
    sk: Skeleton,
    leaf: np.ndarray,
    leaf_mid: list[np.ndarray],
    node_leaf: np.ndarray,
    stem_nodes: np.ndarray,
    *,
    max_length: float,
    stem_clearance: float,
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Stubs join the one leaf they touch: short midribs away from the stem bordering a single leaf.

    A leaf whose midrib is shorter than ``max_length`` node spacings and
    which holds fewer than ``max_length`` skeleton nodes, whose midrib ends
    are both farther than ``stem_clearance`` node spacings from the stem (or
    with no stem in the cluster), and whose nodes border the nodes of exactly
    one other leaf, is a piece of that leaf (torn off by a hole or a fold, or
    a margin SKF followed for a few nodes); it takes that leaf's label. The
    group keeps its longest midrib. (A leaf with a short midrib but many
    nodes is a whole leaf SKF crossed only a few nodes of: it stays.)
    """
    n_leaf = len(leaf_mid)
    if n_leaf < 2:
        return leaf, leaf_mid, node_leaf
    ns = sk.node_spacing
    e = sk.edges
    a, b = (node_leaf[e[:, 0]], node_leaf[e[:, 1]]) if len(e) else (np.zeros(0, np.int64),) * 2
    cross = (a >= 0) & (b >= 0) & (a != b)
    a, b = np.r_[a[cross], b[cross]], np.r_[b[cross], a[cross]]
    length = np.array(
        [float(np.linalg.norm(np.diff(m, axis=0), axis=1).sum()) if len(m) > 1 else 0.0 for m in leaf_mid]
    )
    stem_tree = cKDTree(sk.nodes[stem_nodes]) if stem_nodes.any() else None
    n_nodes = np.bincount(node_leaf[node_leaf >= 0], minlength=n_leaf)
    n_pts = np.bincount(leaf[leaf >= 0], minlength=n_leaf)
    links = []
    # few nodes as well as a short midrib: a whole leaf SKF crossed for a few nodes has many
    for k in np.flatnonzero((length < max_length * ns) & (n_pts > 0) & (n_nodes < max_length)).tolist():
        mid = np.asarray(leaf_mid[k], dtype=np.float64).reshape(-1, 3)
        if stem_tree is not None and float(stem_tree.query(mid[[0, -1]])[0].min()) <= stem_clearance * ns:
            continue
        touching = np.unique(b[a == k])
        if len(touching) == 1:
            links.append((k, int(touching[0])))
    if not links:
        return leaf, leaf_mid, node_leaf
    i, j = np.array(links).T
    n_group, group = graph_components(sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_leaf, n_leaf)))
    new_mid = [leaf_mid[int(np.flatnonzero(group == g)[np.argmax(length[group == g])])] for g in range(n_group)]
    remap = np.r_[group, -1]
    logger.debug("absorbed %d stubs, %d leaves left", n_leaf - n_group, n_group)
    return remap[leaf], new_mid, remap[node_leaf]


def _canonical_order(
    pts: np.ndarray, up: np.ndarray, leaf: np.ndarray, leaf_mid: list[np.ndarray], node_leaf: np.ndarray
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Number leaves by geometry (base height, then tip) so row order never matters."""
    held = np.bincount(leaf[(leaf >= 0) & (leaf < len(leaf_mid))], minlength=len(leaf_mid))
    present = [i for i in range(len(leaf_mid)) if held[i]]
    key = sorted(present, key=lambda i: (round(float(leaf_mid[i][-1] @ up), 9), *np.round(leaf_mid[i][0], 9)))
    remap = np.full(len(leaf_mid) + 1, -1, dtype=np.int64)
    remap[np.asarray(key, dtype=np.int64)] = np.arange(len(key))
    return remap[leaf], [leaf_mid[i] for i in key], remap[node_leaf]
