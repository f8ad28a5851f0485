"""Skeleton Kalman Filtering (SKF): midribs as smooth trajectories on a skeleton.

Zermas et al. 2017, Section III-B, Eqs. 2-6. Skeleton nodes are treated as
noisy measurements of a point moving along the midrib. The state is
``[x, v]`` (position, velocity; 6-vector) with the constant-acceleration model

    x_k = F x_{k-1} + B u,   F = [[I, I dt], [0, I]],  B = [I dt^2/2; I dt],
    u = alpha (1, 1, 1),     z_k = H x_k,  H = (I | 0),
    Q = [[I dt^4/4, I dt^3/2], [I dt^3/2, I dt^2]],    R = sigma^2 I,

with ``dt = 1``, ``alpha = 0.01`` and ``sigma = 0.1``, in the skeleton's own
node-spacing units (coordinates are divided by ``Skeleton.node_spacing``
before filtering, so the filter is scale free). The state starts at an
endpoint with zero velocity and covariance ``P0 = diag(sigma^2 I, I)``
(position known to the measurement noise, velocity to about one node spacing
per step). The endpoint has a single neighbour, so the first step is taken
unconditionally (with zero velocity there is no prediction to test it
against). Then at every step the candidates are the unvisited neighbours of
the current node; the one nearest the prediction is the measurement and is
accepted while ``||x_pred - z|| < d_threshold`` (Eq. 6); the trajectory ends
at the first disagreement.

:func:`segment_leaves` turns the trajectories into leaves (see its docstring).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError
from laiflow.geometry.graph import as_points, check_up
from laiflow.geometry.leafmerge import merge_fragments
from laiflow.geometry.skeleton import ENDPOINT, Skeleton
from laiflow.geometry.stems import stem_cylinder, trunk_nodes

__all__ = [
    "KalmanModel",
    "Midrib",
    "Segmentation",
    "instance_scores",
    "kalman_model",
    "segment_leaves",
    "skf_midribs",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class KalmanModel:
    """Matrices of Eqs. 3-5 (shapes: F (6, 6), B (6, 3), u (3,), H (3, 6), Q (6, 6), R (3, 3), P0 (6, 6))."""

    F: np.ndarray
    B: np.ndarray
    u: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray

    def predict(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A-priori state (6,) and covariance (6, 6) of the next step."""
        return self.F @ x + self.B @ self.u, self.F @ P @ self.F.T + self.Q

    def update(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior state and covariance after measuring position ``z`` (3,)."""
        S = self.H @ P @ self.H.T + self.R
        K = np.linalg.solve(S, self.H @ P).T  # P H^T S^-1 (S and P symmetric)
        x = x + K @ (z - self.H @ x)
        P = (np.eye(6) - K @ self.H) @ P
        return x, P


def kalman_model(*, dt: float = 1.0, alpha: float = 0.01, sigma: float = 0.1) -> KalmanModel:
    """Build the SKF filter of Eqs. 3-5 (unitless: node spacings and steps)."""
    i3, z3 = np.eye(3), np.zeros((3, 3))
    F = np.block([[i3, i3 * dt], [z3, i3]])
    B = np.vstack([i3 * dt**2 / 2, i3 * dt])
    H = np.hstack([i3, z3])
    Q = np.block([[i3 * dt**4 / 4, i3 * dt**3 / 2], [i3 * dt**3 / 2, i3 * dt**2]])
    R = i3 * sigma**2
    P0 = np.block([[R, z3], [z3, i3]])
    return KalmanModel(F=F, B=B, u=np.full(3, float(alpha)), H=H, Q=Q, R=R, P0=P0)


@dataclass(frozen=True)
class Midrib:
    """One SKF trajectory.

    Attributes
    ----------
    nodes : (K,) ndarray of int64
        Skeleton node indices, from the start endpoint on.
    points : (K, 3) ndarray of float
        Their positions (input unit).
    start : int
        The endpoint it started from.
    residuals : (K,) ndarray of float
        ``||x_pred - z||`` of each accepted node, node-spacing units (0 for the first two, NaN for nodes crossed without a measurement).
    """

    nodes: np.ndarray
    points: np.ndarray
    start: int
    residuals: np.ndarray

    @property
    def length(self) -> float:
        """Polyline length (input unit)."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


def _trajectory(
    sk: Skeleton,
    start: int,
    scaled: np.ndarray,
    model: KalmanModel,
    d_threshold: float,
    barrier: np.ndarray,
    max_skip: int = 0,
) -> Midrib:
    path, res = [start], [0.0]
    visited = {start}
    x = np.r_[scaled[start], np.zeros(3)]
    P = model.P0.copy()
    while True:
        cand = [int(c) for c in sk.neighbours(path[-1]) if c not in visited and not barrier[c]]
        if not cand:
            break
        xp, Pp = model.predict(x, P)
        d = np.linalg.norm(scaled[cand] - xp[:3], axis=1)
        j = int(np.argmin(d))
        if len(path) > 1 and d[j] >= d_threshold:
            hop = _coast(sk, cand, xp, Pp, scaled, model, d_threshold, visited, barrier, max_skip)
            if hop is None:
                break
            skipped, z, xp, Pp, dz = hop
            path.extend(skipped)
            res.extend([np.nan] * len(skipped))
            visited.update(skipped)
            x, P = model.update(xp, Pp, scaled[z])
            path.append(z)
            res.append(dz)
            visited.add(z)
            continue
        z = cand[j]
        x, P = model.update(xp, Pp, scaled[z])
        path.append(z)
        res.append(float(d[j]) if len(path) > 2 else 0.0)
        visited.add(z)
    idx = np.asarray(path, dtype=np.int64)
    return Midrib(nodes=idx, points=sk.nodes[idx].copy(), start=int(start), residuals=np.asarray(res))


def _coast(
    sk: Skeleton,
    cand: list[int],
    xp: np.ndarray,
    Pp: np.ndarray,
    scaled: np.ndarray,
    model: KalmanModel,
    d_threshold: float,
    visited: set,
    barrier: np.ndarray,
    max_skip: int,
) -> tuple[list[int], int, np.ndarray, np.ndarray, float] | None:
    """Missed measurement: predict on without an update across up to ``max_skip`` nodes.

    Where another leaf crosses, one level set holds both and its centroid is
    pulled off the midrib, so no neighbour passes Eq. 6. The standard Kalman
    treatment of a missing measurement is to predict again without updating;
    the nodes one hop further are then tested (Eq. 6, same threshold) against
    the prediction one step further. Returns the skipped nodes (the crossing),
    the accepted node, the a-priori state and covariance there and its
    residual, or None (the trajectory ends).
    """
    frontier = list(cand)
    chain_of = {c: [c] for c in cand}
    for _ in range(max_skip):
        xp, Pp = model.predict(xp, Pp)
        nxt: list[int] = []
        for f in frontier:
            for n in sk.neighbours(f).tolist():
                if n in visited or barrier[n] or n in chain_of:
                    continue
                chain_of[n] = chain_of[f] + [n]
                nxt.append(n)
        if not nxt:
            return None
        d = np.linalg.norm(scaled[nxt] - xp[:3], axis=1)
        j = int(np.argmin(d))
        if d[j] < d_threshold:
            z = nxt[j]
            return chain_of[z][:-1], z, xp, Pp, float(d[j])
        frontier = nxt
    return None


def skf_midribs(
    skeleton: Skeleton,
    *,
    d_threshold: float = 1.0,
    sigma: float = 0.1,
    alpha: float = 0.01,
    starts: np.ndarray | None = None,
    barrier: np.ndarray | None = None,
    max_skip: int = 0,
) -> list[Midrib]:
    """Follow the smoothest trajectory from every endpoint (Eqs. 2-6).

    Parameters
    ----------
    skeleton : Skeleton
    d_threshold : float
        Largest accepted distance between prediction and measurement, in
        node spacings (Eq. 6).
    sigma, alpha : float
        Measurement noise (node spacings) and the constant acceleration of Eq. 2.
    starts : (S,) array_like of int, optional
        Start nodes; default every endpoint.
    barrier : (M,) array_like of bool, optional
        Nodes no trajectory may enter (e.g. the stem).
    max_skip : int
        Nodes a trajectory may cross without a measurement passing Eq. 6
        (a leaf crossing it); 0 stops at the first disagreement, as in the paper.

    Returns
    -------
    list of Midrib
        One per start, in the order of ``starts``.
    """
    if not (np.isfinite(d_threshold) and d_threshold > 0):
        raise UsageError(f"d_threshold must be positive (node spacings), got {d_threshold}")
    m = skeleton.n_nodes
    if starts is None:
        starts = np.flatnonzero(skeleton.kind == ENDPOINT)
    block = np.zeros(m, dtype=bool) if barrier is None else np.asarray(barrier, dtype=bool).reshape(m)
    scale = skeleton.node_spacing if skeleton.node_spacing > 0 else 1.0
    scaled = skeleton.nodes / scale
    model = kalman_model(alpha=alpha, sigma=sigma)
    return [
        _trajectory(skeleton, int(s), scaled, model, d_threshold, block, max_skip)
        for s in np.asarray(starts).ravel()
    ]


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


def segment_leaves(
    points: np.ndarray,
    skeleton: Skeleton,
    *,
    up: np.ndarray,
    offset: float,
    spacing: float,
    d_threshold: float = 1.0,
    sigma: float = 0.1,
    alpha: float = 0.01,
    min_leaf_length: float = 3.0,
    find_stem: bool = True,
    max_stem_tilt: float = 30.0,
    min_stem_rise: float = 4.0,
    merge: bool = True,
    max_skip: int = 0,
) -> Segmentation:
    """Split one cluster into leaves and stem with SKF.

    1. The stem is the near-vertical trunk climbed from each root
       (:func:`laiflow.geometry.stems.trunk_nodes`), up through the top whorl.
    2. SKF runs from every endpoint that is not stem; stem nodes stop it.
    3. Trajectories are taken longest first; each claims the nodes no earlier
       one holds and is a leaf if that new part spans at least
       ``min_leaf_length`` node spacings (so duplicates and stubs are not
       leaves, and a cluster holding one leaf stays whole).
    4. Points of a node on several leaf midribs go to the leaf whose local
       midrib segment is nearest.
    5. Nodes on no midrib join the nearest leaf along the skeleton without
       crossing the stem, else the stem; a skeleton component with no midrib
       and no stem is one leaf if it spans ``min_leaf_length`` node spacings.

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
    d_threshold, sigma, alpha : float
        SKF parameters (node spacings), see :func:`skf_midribs`.
    min_leaf_length : float
        Shortest leaf midrib, node spacings.
    find_stem : bool
        Look for a stem climbing from the roots (False: every root is a leaf end).
    max_stem_tilt : float
        Largest tilt of the trunk from ``up``, degrees.
    min_stem_rise : float
        A trunk rising less than this many node spacings is no stem.
    merge : bool
        Join leaf fragments whose midribs continue each other
        (:func:`laiflow.geometry.leafmerge.merge_fragments`).
    max_skip : int
        Nodes a trajectory may coast across without a measurement passing
        Eq. 6 (:func:`skf_midribs`); 0, the paper's rule, is the default
        (2 helps crossing synthetic leaves but cost the noisy Label3DMaize
        multi-view clouds 0.05 recall).

    Returns
    -------
    Segmentation
    """
    pts = as_points(points)
    u = check_up(up)
    sk = skeleton
    if len(pts) != len(sk.point_node):
        raise InputError(f"points have {len(pts)} rows but the skeleton was built from {len(sk.point_node)}; pass the same points")
    if not (np.isfinite(spacing) and spacing > 0):
        raise UsageError(f"spacing must be positive, got {spacing}")
    m, ns = sk.n_nodes, sk.node_spacing
    trunk = (
        trunk_nodes(sk, up=u, max_tilt=max_stem_tilt, min_rise=min_stem_rise * ns)
        if find_stem
        else np.zeros(m, dtype=bool)
    )
    stem_nodes = trunk.copy()
    deg = sk.degree
    starts = np.flatnonzero((deg == 1) & ~stem_nodes)
    mids = skf_midribs(
        sk, d_threshold=d_threshold, sigma=sigma, alpha=alpha, starts=starts, barrier=stem_nodes, max_skip=max_skip
    )
    order = sorted(
        range(len(mids)), key=lambda i: (-round(mids[i].length / ns, 6), *np.round(mids[i].points[0] / ns, 6))
    )
    node_leaf = np.full(m, -1, dtype=np.int64)
    owners: dict[int, list[int]] = {}
    leaf_of_mid: dict[int, int] = {}
    leaf_mid: list[np.ndarray] = []
    for i in order:
        md = mids[i]
        free = node_leaf[md.nodes] < 0
        if free.sum() - 1 < min_leaf_length:
            continue
        lid = len(leaf_mid)
        leaf_of_mid[i] = lid
        leaf_mid.append(md.points)
        node_leaf[md.nodes[free]] = lid
        for nd in md.nodes.tolist():
            owners.setdefault(nd, []).append(i)
    owners = {nd: [i for i in ms if i in leaf_of_mid] for nd, ms in owners.items()}

    usable = ~stem_nodes
    node_leaf = _spread(sk, node_label=node_leaf, usable=usable)
    # what no leaf reaches without crossing the stem is stem (if there is one)
    orphan = usable & (node_leaf < 0)
    if stem_nodes.any() and orphan.any():
        lab = np.where(stem_nodes, 0, -1)
        lab = _spread(sk, node_label=lab, usable=np.ones(m, dtype=bool))
        stem_nodes = stem_nodes | (orphan & (lab == 0))
        orphan &= lab != 0
    if orphan.any():
        node_leaf, leaf_mid = _orphan_leaves(sk, node_leaf, orphan, leaf_mid, min_leaf_length * ns)

    leaf = node_leaf[sk.point_node]
    rows, labs = _contested_points(pts, sk, mids, owners, leaf_of_mid)
    leaf[rows] = labs
    stem = stem_nodes[sk.point_node]
    if stem.any():
        leaf, stem = _leaf_bases_off_the_stem(pts, sk, trunk, stem_nodes, leaf, stem, u)
    leaf[stem] = -1
    if merge:
        leaf, leaf_mid, remap = merge_fragments(pts, leaf, leaf_mid, sk.point_geodesic, node_spacing=ns)
        node_leaf = np.where(node_leaf >= 0, remap[np.maximum(node_leaf, 0)], -1)
    leaf, leaf_mid, node_leaf = _canonical_order(pts, u, leaf, leaf_mid, node_leaf)
    logger.debug("segment_leaves: %d nodes, %d trajectories, %d leaves", m, len(mids), len(leaf_mid))
    return Segmentation(
        leaf=leaf.astype(np.int32),
        stem=stem,
        midribs=leaf_mid,
        node_leaf=node_leaf.astype(np.int32),
        stem_nodes=stem_nodes,
    )


def _leaf_bases_off_the_stem(
    pts: np.ndarray,
    sk: Skeleton,
    trunk: np.ndarray,
    stem_nodes: np.ndarray,
    leaf: np.ndarray,
    stem: np.ndarray,
    up: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Points of stem nodes outside the stem cylinder join the nearest leaf point.

    Stem nodes are level sets: where a leaf leaves the stem they hold its base
    too. Only points within the stem cylinder (:func:`stem_cylinder`) stay
    stem; the others take the leaf of the nearest leaf point within one bin
    width (else they stay stem: the whorl's tip, no leaf near).
    """
    leaf, stem = leaf.copy(), stem.copy()
    if not trunk.any():
        return leaf, stem
    wall = stem_cylinder(pts, sk, trunk, up=up, members=stem_nodes)
    off = np.flatnonzero(stem & ~wall)
    has = np.flatnonzero((leaf >= 0) & ~stem)
    if not len(off) or not len(has):
        return leaf, stem
    d, j = cKDTree(pts[has]).query(pts[off], distance_upper_bound=sk.bin_width, workers=-1)
    hit = np.isfinite(d)
    leaf[off[hit]] = leaf[has[j[hit]]]
    stem[off[hit]] = False
    return leaf, stem


def _orphan_leaves(
    sk: Skeleton, node_leaf: np.ndarray, orphan: np.ndarray, leaf_mid: list[np.ndarray], min_len: float
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Skeleton components with no midrib and no stem: one leaf each if long enough."""
    from scipy.sparse.csgraph import connected_components

    _, comp = connected_components(_node_graph(sk, orphan), directed=False)
    node_leaf = node_leaf.copy()
    leaf_mid = list(leaf_mid)
    for c in np.unique(comp[orphan]):
        nodes = np.flatnonzero(orphan & (comp == c))
        pos = sk.nodes[nodes]
        if np.ptp(pos, axis=0).max() < min_len:
            continue
        node_leaf[nodes] = len(leaf_mid)
        leaf_mid.append(pos[np.argsort(-sk.node_geodesic[nodes], kind="stable")])
    return node_leaf, leaf_mid


def _canonical_order(
    pts: np.ndarray, up: np.ndarray, leaf: np.ndarray, leaf_mid: list[np.ndarray], node_leaf: np.ndarray
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Number leaves by geometry (base height, then tip) so row order never matters."""
    present = [i for i in range(len(leaf_mid)) if (leaf == i).any()]
    key = sorted(present, key=lambda i: (round(float(leaf_mid[i][-1] @ up), 9), *np.round(leaf_mid[i][0], 9)))
    remap = np.full(len(leaf_mid) + 1, -1, dtype=np.int64)
    remap[np.asarray(key, dtype=np.int64)] = np.arange(len(key))
    return remap[leaf], [leaf_mid[i] for i in key], remap[node_leaf]


def instance_scores(pred: np.ndarray, truth: np.ndarray, *, iou: float = 0.5) -> dict[str, float]:
    """Instance recall and precision at an IoU threshold.

    Parameters
    ----------
    pred, truth : (N,) array_like of int
        Instance id per point, negative for none. Above ``iou >= 0.5`` a
        match is one to one.
    iou : float
        Smallest intersection over union of a match.

    Returns
    -------
    dict
        ``n_true``, ``n_pred``, ``matched``, ``recall``, ``precision``.
    """
    p = np.asarray(pred).reshape(-1)
    t = np.asarray(truth).reshape(-1)
    if len(p) != len(t):
        raise UsageError(f"pred has {len(p)} rows and truth {len(t)}; pass one id per point for both")
    pu, pc = np.unique(p[p >= 0], return_counts=True)
    tu, tc = np.unique(t[t >= 0], return_counts=True)
    both = (p >= 0) & (t >= 0)
    pairs, inter = np.unique(np.stack([p[both], t[both]], axis=1), axis=0, return_counts=True)
    if len(pairs):
        union = pc[np.searchsorted(pu, pairs[:, 0])] + tc[np.searchsorted(tu, pairs[:, 1])] - inter
        good = inter / union >= iou
        matched_t = len(np.unique(pairs[good, 1]))
        matched_p = len(np.unique(pairs[good, 0]))
    else:
        matched_t = matched_p = 0
    return {
        "n_true": int(len(tu)),
        "n_pred": int(len(pu)),
        "matched": int(matched_t),
        "recall": matched_t / len(tu) if len(tu) else 1.0,
        "precision": matched_p / len(pu) if len(pu) else 1.0,
    }
