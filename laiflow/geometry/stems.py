"""Stems: where plants stand, the trunk of a skeleton, and which plant owns each leaf.

* :func:`find_stems` finds stem columns in horizontal slabs of the plant
  points: 2D clusters of a slab that are compact (narrower than
  ``max_diameter``) and round (not the thin section of a leaf), linked
  upward through consecutive slabs while they stay above each other. A chain
  rising at least ``min_length`` is a stem; its base is the lowest section,
  dropped onto the soil plane. A plant whose stem base is hidden still gives
  a chain higher up: its base is then the lowest point of that column.
* :func:`trunk_nodes` climbs a skeleton from its roots along the most
  vertical continuation: the stem and the top whorl, which SKF must not enter.
* :func:`assign_plants` gives every point the plant whose stem base is
  nearest along the neighbourhood graph; a leaf goes, whole, to the plant
  its attachment (the leaf's points nearest to any base along the graph) is
  connected to, so leaves touching across rows do not merge plants.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy import sparse
from scipy.spatial import cKDTree

from laiflow.errors import UsageError
from laiflow.geometry.graph import as_points, check_up, geodesic_from, neighbourhood_graph

__all__ = ["Stem", "assign_plants", "find_stems", "stem_cylinder", "stems_in_cluster", "trunk_nodes"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Stem:
    """One plant's stem.

    Attributes
    ----------
    base : (3,) ndarray of float
        Foot of the stem on the soil plane (input unit, metres in the pipeline).
    foot : (3,) ndarray of float
        Centre of the lowest detected stem section (on the plant points).
    axis : (3,) ndarray of float
        Unit direction of the stem, pointing away from the soil.
    height : float
        Height above the soil of the top of the detected stem column.
    radius : float
        Mean radius of the stem sections.
    """

    base: np.ndarray
    foot: np.ndarray
    axis: np.ndarray
    height: float
    radius: float


def _slab_sections(
    xy: np.ndarray, link: float, min_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """2D clusters of one slab: (n_sec,) ids per point and counts."""
    n = len(xy)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    pairs = cKDTree(xy).query_pairs(link, output_type="ndarray")
    g = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    return lab, np.bincount(lab)


def find_stems(
    points: np.ndarray,
    *,
    up: np.ndarray,
    offset: float,
    spacing: float,
    max_diameter: float = 0.06,
    min_length: float = 0.05,
    search_height: float = 0.4,
    slab: float | None = None,
    min_roundness: float = 0.15,
    min_separation: float | None = None,
    max_tilt: float = 30.0,
) -> list[Stem]:
    """Find plant stems standing on the soil.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        Plant points (ground and noise removed).
    up : (3,) array_like of float
        Unit soil normal pointing to the plants.
    offset : float
        Plane offset: height = ``points @ up + offset`` (metres).
    spacing : float
        Point spacing, metres.
    max_diameter : float
        Widest stem section, metres.
    min_length : float
        Shortest stem column, metres.
    search_height : float
        Stems are searched below this height above the soil, metres.
    slab : float, optional
        Slab thickness, metres; default ``max(3 * spacing, max_diameter / 6)``.
    min_roundness : float
        Smallest ratio of the minor to the major 2D eigenvalue of a stem section.
    min_separation : float, optional
        Stems closer than this (horizontally) are one; default ``max_diameter``.
    max_tilt : float
        Largest angle between a stem's axis and ``up``, degrees.

    Returns
    -------
    list of Stem
        Ordered by base position along the first horizontal axis, then the second.
    """
    pts = as_points(points)
    u = check_up(up)
    for name, v in (("spacing", spacing), ("max_diameter", max_diameter), ("min_length", min_length)):
        if not (np.isfinite(v) and v > 0):
            raise UsageError(f"{name} must be positive, got {v}")
    h = pts @ u + float(offset)
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    xy = np.stack([pts @ e1, pts @ e2], axis=1)
    dz = float(slab) if slab else max(3.0 * spacing, max_diameter / 6.0)
    sep = float(min_separation) if min_separation else max_diameter
    low = h < search_height
    if not low.any():
        return []
    h0 = float(h[low].min())
    level = np.floor((h - h0) / dz).astype(np.int64)
    sections = []  # (level, centre xy (2,), radius, mean height)
    for lv in np.unique(level[low]):
        idx = np.flatnonzero(low & (level == lv))
        lab, cnt = _slab_sections(xy[idx], 3.0 * spacing, 4)
        for s in np.flatnonzero(cnt >= 5):
            q = xy[idx[lab == s]]
            c = q.mean(axis=0)
            ev = np.linalg.eigvalsh(np.cov((q - c).T))
            diam = 2.0 * float(np.linalg.norm(q - c, axis=1).max())
            if diam <= max_diameter and ev[0] >= min_roundness * max(ev[1], 1e-30):
                sections.append((int(lv), c, diam / 2.0, float(h[idx[lab == s]].mean())))
    chains = _chain_sections(sections, link=max_diameter / 2.0)
    stems: list[Stem] = []
    for ch in sorted(chains, key=lambda c: c[0][3]):
        rise = ch[-1][3] - ch[0][3] + dz
        if rise < min_length:
            continue
        ch = _extend_down(ch, xy, h, level, low)
        foot_xy = ch[0][1]
        if any(np.linalg.norm(foot_xy - (s.foot @ np.stack([e1, e2], 1))) < sep for s in stems):
            continue
        cen = np.array([c[1][0] * e1 + c[1][1] * e2 + (c[3] - float(offset)) * u for c in ch])
        axis = u if len(cen) < 2 else np.linalg.svd(cen - cen.mean(0), full_matrices=False)[2][0]
        axis = axis if axis @ u >= 0 else -axis
        if axis @ u < np.cos(np.deg2rad(max_tilt)):
            continue  # a chain of small sections walking sideways: a sloping leaf, not a stem
        foot = cen[0]
        base = foot - (foot @ u + float(offset)) * u
        stems.append(
            Stem(base=base, foot=foot, axis=axis, height=float(ch[-1][3]), radius=float(np.mean([c[2] for c in ch])))
        )
    stems.sort(key=lambda s: (round(float(s.base @ e1), 9), round(float(s.base @ e2), 9)))
    logger.debug("find_stems: %d sections, %d chains, %d stems", len(sections), len(chains), len(stems))
    return stems


def _chain_sections(sections: list, *, link: float) -> list[list]:
    """Link sections of consecutive slabs lying above each other into chains."""
    by_level: dict[int, list[int]] = {}
    for i, s in enumerate(sections):
        by_level.setdefault(s[0], []).append(i)
    chain_of = [-1] * len(sections)
    chains: list[list] = []
    for lv in sorted(by_level):
        for i in by_level[lv]:
            best, bd = -1, link
            for j in by_level.get(lv - 1, []) + by_level.get(lv - 2, []):
                d = float(np.linalg.norm(sections[i][1] - sections[j][1]))
                if d <= bd and chains[chain_of[j]][-1] is sections[j]:
                    best, bd = j, d
            if best >= 0:
                chain_of[i] = chain_of[best]
                chains[chain_of[i]].append(sections[i])
            else:
                chain_of[i] = len(chains)
                chains.append([sections[i]])
    return chains


def _extend_down(
    chain: list, xy: np.ndarray, h: np.ndarray, level: np.ndarray, low: np.ndarray, *, min_points: int = 5
) -> list:
    """Follow a stem column down to the soil where leaf bases hide it from the section test.

    Low on the stem, leaves leave it every few centimetres: a slab's 2D
    cluster is then the stem ring plus leaf bases, too wide to be a section,
    and the column found starts above them. Below its lowest section, the
    points of each slab within 1.25 stem radii of the column's centre (the
    median of the points there, so leaf bases pull it little) continue it,
    down to the lowest slab, with at most one empty slab between.
    """
    ch = list(chain)
    r = float(np.median([c[2] for c in ch]))
    lv, miss = ch[0][0] - 1, 0
    while lv >= 0 and miss < 2:
        idx = np.flatnonzero(low & (level == lv))
        near = idx[np.linalg.norm(xy[idx] - ch[0][1], axis=1) <= 1.25 * r]
        if len(near) < min_points:
            miss += 1
            lv -= 1
            continue
        ch.insert(0, (int(lv), np.median(xy[near], axis=0), r, float(h[near].mean())))
        miss = 0
        lv -= 1
    return ch


def stems_in_cluster(points: np.ndarray, stems: list[Stem], *, spacing: float) -> list[int]:
    """Indices of the stems whose foot lies on this cluster's points (within radius + 3 spacings)."""
    pts = as_points(points)
    if not stems or not len(pts):
        return []
    d, _ = cKDTree(pts).query(np.array([s.foot for s in stems]), workers=-1)
    return [i for i, s in enumerate(stems) if d[i] <= s.radius + 3.0 * spacing]


def _alignment(d: np.ndarray, u: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(d, axis=1)
    return np.where(nrm > 0, d @ u / np.maximum(nrm, 1e-300), -1.0)


def trunk_nodes(
    skeleton,
    *,
    up: np.ndarray,
    max_tilt: float = 30.0,
    min_rise: float = 0.0,
    lookback: int = 3,
    max_widening: float = 2.5,
    max_offset: float = 1.0,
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
    away from the stem's axis (before this the trunk climbed the upright top
    leaves and the bases of steep leaves). A climb rising less than
    ``min_rise`` (input unit) is not a trunk.

    Returns
    -------
    (M,) ndarray of bool
    """
    u = check_up(up)
    cos_max = float(np.cos(np.deg2rad(max_tilt)))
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
            near = _near_axis(pos, path, u, max_offset * float(np.median(rad[path]))) if len(path) >= lookback else None
            ok = (rad[cand] <= wide) & (near(cand) if near else True)
            score = np.where(ok, _alignment(pos[cand] - ref, u), -1.0)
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
        if float((pos[path[-1]] - pos[path[0]]) @ u) >= min_rise and len(path) > 1:
            out[path] = True
    return out


def _axis_line(pos: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and unit direction (towards ``u``) of the line best fitting ``pos`` (K, 3)."""
    c = pos.mean(axis=0)
    a = np.linalg.svd(pos - c, full_matrices=False)[2][0] if len(pos) > 1 else u
    return c, (a if a @ u >= 0 else -a)


def _off_axis(q: np.ndarray, c: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Distance of points ``q`` (K, 3) from the line through ``c`` along unit ``a``."""
    r = q - c
    return np.linalg.norm(r - (r @ a)[:, None] * a, axis=1)


def _near_axis(pos: np.ndarray, path: list[int], u: np.ndarray, limit: float):
    """Test of nodes lying within ``limit`` of the line through the trunk ``path`` so far."""
    c, a = _axis_line(pos[path], u)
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


def assign_plants(
    points: np.ndarray,
    leaf_labels: np.ndarray,
    stems: list[Stem],
    *,
    spacing: float,
    graph_radius: float = 2.5,
    k: int = 12,
    attach_fraction: float = 0.1,
) -> np.ndarray:
    """Plant index of every point.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        All plant points of the scene.
    leaf_labels : (N,) array_like of int
        Leaf id per point, -1 for none (stem, unassigned). Ids are global.
    stems : list of Stem
    spacing : float
        Point spacing (unit of ``points``).
    graph_radius : float
        Longest graph edge, in spacings.
    k : int
        Graph neighbours per point.
    attach_fraction : float
        Fraction of a leaf's points, nearest to a base along the graph, that
        vote for its plant.

    Returns
    -------
    (N,) ndarray of int32
        Index into ``stems``; every leaf is whole in one plant. Points no base
        reaches along the graph take the stem nearest horizontally to them
        (-1 only when there are no stems).
    """
    pts = as_points(points)
    lab = np.asarray(leaf_labels).reshape(-1)
    if len(lab) != len(pts):
        raise UsageError(f"leaf_labels has {len(lab)} rows, points {len(pts)}; pass one label per point")
    n = len(pts)
    if not stems:
        return np.full(n, -1, dtype=np.int32)
    graph = neighbourhood_graph(pts, radius=graph_radius * spacing, k=k)
    feet = np.array([s.foot for s in stems])
    _, src = cKDTree(pts).query(feet, workers=-1)
    geo, plant = geodesic_from(graph, np.atleast_1d(src))
    lost = plant < 0
    if lost.any():
        axes = np.array([s.axis for s in stems])
        rel = pts[lost][:, None, :] - feet[None, :, :]
        along = np.einsum("nsk,sk->ns", rel, axes)
        perp = np.linalg.norm(rel - along[..., None] * axes[None], axis=2)
        plant[lost] = np.argmin(perp, axis=1)
        geo[lost] = np.inf
    out = plant.astype(np.int32)
    leaves = np.unique(lab[lab >= 0])
    if len(leaves):
        order = np.lexsort((geo, lab))
        sl = lab[order]
        starts = np.searchsorted(sl, leaves)
        ends = np.searchsorted(sl, leaves, side="right")
        for lf, a, b in zip(leaves, starts, ends):
            take = order[a : a + max(1, int(np.ceil(attach_fraction * (b - a))))]
            votes = np.bincount(plant[take], minlength=len(stems))
            out[order[a:b]] = int(np.argmax(votes))
    return out
