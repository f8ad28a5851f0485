"""The trunk of a skeleton: the near-vertical climb from each root, and the stem points on it.

* :func:`trunk_nodes` climbs a skeleton from its roots along the most
  vertical continuation: the stem and the top whorl, which SKF must not enter.
* :func:`stem_cylinder` keeps, of the trunk nodes' points, those inside the
  stem cylinder (not the leaf bases leaving it).

Beyond the paper, whose SKF starts from every endpoint: the stem is a barrier SKF does not
enter (:func:`laiflow.geometry.segment.leaves.segment_leaves`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points, check_up

__all__ = ["FOOT_RING_SHIFT", "TrunkRules", "stem_cylinder", "trunk_nodes"]

#: At the foot (before the climb has risen one skeleton bin width), a level set whose centroid
#: moved less than this fraction of its own radius is a ring centred where the last one was
#: (soil or a pot's surface around the foot, not labelled ground): its step points nowhere and
#: passes the tilt test (docs/method.md, SKF: the stem on an unlabelled soil disc).
FOOT_RING_SHIFT = 0.5


@dataclass(frozen=True)
class TrunkRules:
    """How :func:`~laiflow.geometry.segment.leaves.segment_leaves` finds the stem (its step 1).

    The field defaults are the only copy: :func:`trunk_nodes` and the ``segment.skf``
    stage's parameters default to these.

    Attributes
    ----------
    find_stem : bool
        Look for a stem climbing from the roots (False: every root is a leaf end).
    max_stem_tilt : float
        Largest tilt of the trunk from up, degrees (``max_tilt`` of :func:`trunk_nodes`).
    min_stem_rise : float
        A trunk rising less than this many node spacings is no stem.
    stem_top_offset : float
        The trunk ends below its top run of nodes lying farther than this many
        median trunk half-widths from the axis of the trunk below them
        (``top_offset`` of :func:`trunk_nodes`; 0 keeps the whole climb): the top
        leaf leaves the stem's top 20-30 degrees from vertical, within the climb's
        tilt limit, and 25-60 mm of its base were labelled stem. 0.3 against 0
        (no trim) moved the mean total-area error on synthetic exp1-6 from
        3.8/2.4/3.1/1.2/3.3/3.8 to 2.5/2.8/1.9/0.7/2.8/3.2 % (seeds 0-4, LAI error
        3.7-5.0 -> 2.6-3.6 %) and from 2.8/2.4/3.9/2.6/3.8/4.0 to
        1.7/2.5/2.7/1.5/2.2/2.5 % on held-out seeds 5-9; 0.2-0.5 measured within a
        few tenths of 0.3. Label3DMaize multi-view leaf recall unchanged (74.6 %).
    """

    find_stem: bool = True
    max_stem_tilt: float = 30.0
    min_stem_rise: float = 4.0
    stem_top_offset: float = 0.3


def _alignment(d: np.ndarray, u: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(d, axis=1)
    return np.where(nrm > 0, d @ u / np.maximum(nrm, 1e-300), -1.0)


def trunk_nodes(
    skeleton,
    *,
    up: np.ndarray,
    max_tilt: float = TrunkRules.max_stem_tilt,
    min_rise: float = 0.0,
    lookback: int = 3,
    max_widening: float = 2.5,
    max_offset: float = 1.0,
    top_offset: float = TrunkRules.stem_top_offset,
    foot_ring_shift: float = FOOT_RING_SHIFT,
) -> np.ndarray:
    """Nodes of the near-vertical trunk climbed from each root of a skeleton.

    From a root, the next node is the unvisited neighbour whose direction from
    the node ``lookback`` steps back is most aligned with ``up``; when it
    tilts more than ``max_tilt`` degrees, the climb may still pass that node
    if a node two steps ahead is in line (a junction whose centroid a leaf
    base pulls sideways), else it stops. It also stops where the sections
    widen past ``max_widening`` times the median half-width of the trunk so
    far (an unfolded leaf leaving the whorl; rolled leaves stay compact), and
    never takes a node lying farther than ``max_offset`` median half-widths
    from the straight line fitted through the trunk so far: a leaf leaving
    the whorl at 20-30 degrees from vertical passes the tilt test, but walks
    away from the stem's axis. That still lets the climb go a half-width or
    so up the top leaf, which leaves the stem's top at 20-30 degrees: so the
    climb then drops its top run of nodes lying farther than ``top_offset``
    median half-widths from the line fitted through the trunk below them
    (0: keep them). A climb rising less than ``min_rise`` is not a trunk.

    Parameters
    ----------
    skeleton : Skeleton
        The cluster's skeleton; the climb starts at its ``root_nodes``.
    up : (3,) array_like of float
        Soil normal pointing to the plants.
    max_tilt : float
        Largest tilt of a step from ``up``, degrees.
    min_rise : float
        Shortest rise of a trunk, unit of the skeleton.
    lookback : int
        Nodes back from the head whose position a step's direction is taken from.
    max_widening : float
        Widest section, in median half-widths of the trunk so far.
    max_offset : float
        Farthest a node may lie from the trunk's axis, in median half-widths.
    top_offset : float
        The top run off the axis below it by more than this many median half-widths is dropped.

    Returns
    -------
    (M,) ndarray of bool
        True for the trunk nodes of every root.
    """
    u = check_up(up)
    cos_max = float(np.cos(np.deg2rad(max_tilt)))
    bin_width = float(getattr(skeleton, "bin_width", 0.0) or 0.0)
    out = np.zeros(skeleton.n_nodes, dtype=bool)
    pos, rad = skeleton.nodes, skeleton.node_radius
    for r in np.unique(skeleton.root_nodes):
        path = [int(r)]
        seen = {int(r)}
        while True:
            cand = [int(c) for c in skeleton.neighbours(path[-1]) if c not in seen]
            if not cand:
                break
            ref = pos[path[max(0, len(path) - lookback)]]
            # an unfolded leaf is wider than the stem: a section much wider than the trunk so far ends it
            wide = max_widening * float(np.median(rad[path])) if len(path) >= lookback else np.inf
            near = (
                _near_axis(pos, path, u, max_offset * float(np.median(rad[path])), cos_max)
                if len(path) >= lookback
                else None
            )
            ok = (rad[cand] <= wide) & (near(cand) if near else True)
            score = np.where(ok, _alignment(pos[cand] - ref, u), -1.0)
            if float((pos[path[-1]] - pos[path[0]]) @ u) < bin_width:
                # at the foot, before the climb has risen one level set: a level set whose centroid
                # stays within ``foot_ring_shift`` of its own radius (a ring spreading over soil or
                # a pot's surface not labelled ground, centred where the last one was) points
                # nowhere, so its step is no tilt: it passes, after any step that climbs
                step = np.linalg.norm(pos[cand] - pos[path[-1]], axis=1)
                still = step < foot_ring_shift * rad[cand]
                score = np.where(ok & still, np.maximum(score, cos_max), score)
            j = int(np.argmax(score))
            if score[j] >= cos_max:
                path.append(cand[j])
                seen.add(cand[j])
                continue
            # a junction centroid pulled sideways by a leaf base: look two nodes ahead
            two = [(c, int(c2)) for c in cand for c2 in skeleton.neighbours(c) if c2 not in seen and c2 != c]
            if not two:
                break
            nxt2 = np.array([t[1] for t in two])
            ok2 = (rad[nxt2] <= wide) & (near(nxt2) if near else True)
            s2 = np.where(ok2, _alignment(pos[nxt2] - ref, u), -1.0)
            k = int(np.argmax(s2))
            if s2[k] < cos_max:
                break
            path.extend(two[k])
            seen.update(two[k])
        path = _trim_top(pos, rad, path, u, top_offset)
        if float((pos[path[-1]] - pos[path[0]]) @ u) >= min_rise and len(path) > 1:
            out[path] = True
    return out


def _trim_top(
    pos: np.ndarray, rad: np.ndarray, path: list[int], u: np.ndarray, limit: float, max_rise: float = 3.0
) -> list[int]:
    """``path`` without its top run of nodes off the axis of the nodes below it (a leaf leaving the stem's top).

    The run is the longest top part whose every node lies farther than ``limit``
    median half-widths from the line fitted through the nodes below it and that
    rises at most ``max_rise`` median half-widths (the climb stops about a
    half-width off the axis, see :func:`trunk_nodes`, which a leaf leaving 20
    degrees from vertical reaches within 3; without that bound a sparse plant
    lost the top of its stems, ``docs/method.md``, SKF). Centroids pulled sideways
    by leaf insertions mid-stem do not form such a run: only the climb's end is cut.
    """
    if limit <= 0 or len(path) < 6:
        return path
    hw = float(np.median(rad[path]))
    h = pos[path] @ u
    cut = len(path)
    for m in range(1, len(path) // 2 + 1):
        k = len(path) - m
        if h[-1] - h[k] > max_rise * hw:
            break
        c, a = _axis_line(pos[path[:k]], u)
        off = _off_axis(pos[path[k:]], c, a)
        if not (off > limit * hw).all():
            break
        cut = k
    return path[:cut]


def _axis_line(pos: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and unit direction (towards ``u``) of the line best fitting ``pos`` (K, 3)."""
    c = pos.mean(axis=0)
    a = np.linalg.svd(pos - c, full_matrices=False)[2][0] if len(pos) > 1 else u
    return c, (a if a @ u >= 0 else -a)


def _off_axis(q: np.ndarray, c: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Distance of points ``q`` (K, 3) from the line through ``c`` along unit ``a``."""
    r = q - c
    return np.linalg.norm(r - (r @ a)[:, None] * a, axis=1)


def _near_axis(pos: np.ndarray, path: list[int], u: np.ndarray, limit: float, cos_max: float = -1.0):
    """Test of nodes lying within ``limit`` of the line through the trunk ``path`` so far.

    A path that has not risen yet is no column: around a foot whose soil or pot surface
    is not labelled ground (no soil plane found), the first level sets are rings spreading
    over that surface, and the line through their centroids lies near horizontal, so the
    stem rising from them lies off it by its whole rise. Where the fitted line tilts more
    than the climb's own limit (``cos_max``, the cosine of ``max_tilt``), the axis is
    ``u`` through the path's top node instead: the stem rises straight up from where the
    climb stands.
    """
    c, a = _axis_line(pos[path], u)
    if a @ u < cos_max:
        c, a = pos[path[-1]], u
    return lambda nodes: _off_axis(pos[np.asarray(nodes)], c, a) <= limit


def stem_cylinder(
    points: np.ndarray,
    skeleton,
    trunk: np.ndarray,
    *,
    up: np.ndarray,
    members: np.ndarray | None = None,
    window: int = 2,
    radius_factor: float = 1.6,
) -> np.ndarray:
    """Which points of the trunk nodes lie on the stem itself, not on a leaf base.

    A trunk node at a leaf insertion holds the ring of stem points and the
    base of the leaf leaving it. Each trunk node gets a local axis: the line
    fitted through the trunk nodes up to ``window`` steps below and above it
    (trunk nodes ordered by height). The stem radius is the median distance
    of the trunk points from their local axis (the cylinder wall; leaf bases
    lie farther out and are a minority); points within ``radius_factor`` x
    that radius are stem.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The points the skeleton was built from.
    skeleton : Skeleton
    trunk : (M,) ndarray of bool
        Trunk nodes (:func:`trunk_nodes`), possibly of several roots.
    up : (3,) array_like of float
        Soil normal pointing to the plants.
    members : (M,) ndarray of bool, optional
        Nodes whose points are tested (default ``trunk``); a node that is not
        on the trunk is measured against the local axis of the nearest
        trunk node.
    window : int
        Trunk nodes on each side fitting a node's local axis.
    radius_factor : float
        Stem points lie within this many stem radii of the axis.

    Returns
    -------
    (N,) ndarray of bool
        True for the points of trunk nodes inside the stem cylinder.
    """
    pts = as_points(points)
    u = check_up(up)
    out = np.zeros(len(pts), dtype=bool)
    nodes = np.flatnonzero(trunk)
    if not len(nodes):
        return out
    pos = skeleton.nodes
    m = len(pos)
    centre, direction = np.zeros((m, 3)), np.tile(u, (m, 1))
    # trunks of different roots are separate chains: split them by skeleton root
    for r in np.unique(skeleton.node_root[nodes]):
        chain = nodes[skeleton.node_root[nodes] == r]
        chain = chain[np.argsort(pos[chain] @ u, kind="stable")]
        for i, nd in enumerate(chain):
            centre[nd], direction[nd] = _axis_line(pos[chain[max(0, i - window) : i + window + 1]], u)
    test = trunk if members is None else np.asarray(members, dtype=bool) | trunk
    ref = np.arange(m)
    other = np.flatnonzero(test & ~trunk)
    if len(other):
        ref[other] = nodes[cKDTree(pos[nodes]).query(pos[other])[1]]
    idx = np.flatnonzero(test[skeleton.point_node])
    nd = ref[skeleton.point_node[idx]]
    rel = pts[idx] - centre[nd]
    dist = np.linalg.norm(rel - np.einsum("nk,nk->n", rel, direction[nd])[:, None] * direction[nd], axis=1)
    on_trunk = trunk[skeleton.point_node[idx]]
    radius = float(np.median(dist[on_trunk]))
    out[idx] = dist <= radius_factor * radius
    return out
