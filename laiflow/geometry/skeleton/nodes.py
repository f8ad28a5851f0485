"""Level-set nodes of the skeleton: merging small components, pruning spurs, adding tips.

Helpers of :func:`laiflow.geometry.skeleton.level_sets.build_skeleton` (steps 3-6 of its
method). They work on per-point node labels (``comp``, one int per point) and
on node pairs (``pair``, (E, 2) int64, ``pair[:, 0] < pair[:, 1]``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["add_tips", "centroids", "merge_small", "node_pairs", "node_radius", "prune"]


def node_pairs(comp: np.ndarray, rows: np.ndarray, cols: np.ndarray, m: int) -> np.ndarray:
    """Distinct node pairs joined by at least one point edge, as (E, 2) int64 with ``a < b``.

    ``rows``/``cols`` are the point edges of a symmetric graph (each undirected
    edge in both directions), so every pair shows up as ``a < b`` once at least.
    Pairs are deduplicated through the 1-D key ``a * m + b`` (a sort of int64, not
    ``np.unique(axis=0)`` on rows).
    """
    a, b = comp[rows], comp[cols]
    keep = a < b
    key = np.unique(a[keep].astype(np.int64) * int(m) + b[keep])
    return np.stack([key // m, key % m], axis=1).astype(np.int64)


def centroids(points: np.ndarray, label: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) centroid and (M,) point count of each of the ``m`` labels of ``points`` (N, 3)."""
    count = np.bincount(label, minlength=m).astype(np.float64)
    c = np.stack([np.bincount(label, points[:, a], minlength=m) for a in range(3)], axis=1)
    return c / np.maximum(count, 1)[:, None], count


def merge_small(comp: np.ndarray, rows: np.ndarray, cols: np.ndarray, min_pts: int) -> np.ndarray:
    """Merge components smaller than ``min_pts`` points into their largest neighbour.

    Parameters
    ----------
    comp : (N,) ndarray of int
        Component of every point.
    rows, cols : (E,) ndarray of int
        Point edges (both directions of every undirected edge).
    min_pts : int
        Smallest component kept on its own.

    Returns
    -------
    (N,) ndarray of int
        Component of every point after merging, renumbered ``0 .. M-1``.
    """
    for _ in range(3):
        size = np.bincount(comp)
        at, to = comp[rows], comp[cols]  # each edge's two components, gathered once a pass
        cand = (size[at] < min_pts) & (at != to)
        if not cand.any():
            break
        a, b = at[cand], to[cand]
        order = np.lexsort((-size[b], a))
        a, b = a[order], b[order]
        first = np.r_[True, a[1:] != a[:-1]]
        remap = np.arange(len(size))
        remap[a[first]] = b[first]
        # resolve chains a->b->c (at most a few hops)
        for _ in range(4):
            remap = remap[remap]
        comp = remap[comp]
    _, comp = np.unique(comp, return_inverse=True)
    return comp


def prune(
    m: int,
    edges: np.ndarray,
    radius: np.ndarray,
    protected: np.ndarray,
    min_length: float,
    factor: float,
    pos: np.ndarray,
) -> np.ndarray:
    """Merge spurious short branches into their junction (step 5 of the skeleton).

    A branch runs from an endpoint to its first intersection; it is spurious when shorter
    than ``factor`` times the junction's radius or than ``min_length``. The shortest go first,
    never all of a junction's edges; up to six passes (a merge can leave a new spur).

    Parameters
    ----------
    m : int
        Number of nodes.
    edges : (E, 2) ndarray of int
        Node pairs.
    radius : (M,) ndarray of float
        Largest distance of a node's points from its centroid (unit of ``pos``).
    protected : (M,) ndarray of bool
        Nodes never merged (given roots); a branch reaching one is kept.
    min_length : float
        Branches shorter than this are spurious whatever the junction (unit of ``pos``).
    factor : float
        Branches shorter than this many junction radii are spurious.
    pos : (M, 3) ndarray of float
        Node positions.

    Returns
    -------
    (M,) ndarray of int
        The node every node is merged into (itself when kept).
    """
    merged = np.arange(m)
    edge_set = {tuple(e) for e in edges.tolist()}
    for _ in range(6):
        adj: list[set[int]] = [set() for _ in range(m)]
        for a, b in edge_set:
            adj[a].add(b)
            adj[b].add(a)
        deg = np.array([len(s) for s in adj])
        branches: dict[int, list[tuple[float, list[int]]]] = {}
        for e in np.flatnonzero(deg == 1):
            if protected[e]:
                continue
            path, prev, cur, length = [int(e)], -1, int(e), 0.0
            junction = -1
            while True:
                nxt = [n for n in adj[cur] if n != prev]
                if not nxt:
                    break
                n = nxt[0]
                length += float(np.linalg.norm(pos[n] - pos[cur]))
                if deg[n] >= 3:
                    junction = n
                    break
                if deg[n] == 1 or protected[n]:
                    break
                path.append(n)
                prev, cur = cur, n
            if junction < 0:
                continue
            if length < max(factor * radius[junction], min_length):
                branches.setdefault(junction, []).append((length, path))
        if not branches:
            break
        for j, items in branches.items():
            items.sort(key=lambda t: t[0])
            keep_deg = len(adj[j])
            for _, path in items:
                if keep_deg <= 1:
                    break
                keep_deg -= 1
                for n in path:
                    merged[n] = j
                    for nb in list(adj[n]):
                        edge_set.discard((min(n, nb), max(n, nb)))
    # chains of merges resolve to their final junction
    for _ in range(8):
        merged = merged[merged]
    return merged


def node_radius(pts: np.ndarray, pos: np.ndarray, comp: np.ndarray, m: int) -> np.ndarray:
    """(M,) largest distance of a node's points ``pts`` (N, 3) from its position ``pos`` (M, 3)."""
    d = np.linalg.norm(pts - pos[comp], axis=1)
    r = np.zeros(m)
    np.maximum.at(r, comp, d)
    return r


def add_tips(
    pts: np.ndarray,
    geo: np.ndarray,
    comp: np.ndarray,
    pair: np.ndarray,
    m: int,
    root_nodes: np.ndarray,
    bin_width: float,
) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray], int]:
    """Give every endpoint but the given roots a tip node at its far end.

    The tip node holds the outer half (by geodesic distance: the far half, or
    the near half at a default root, which lies at a geodesic minimum) of the
    endpoint's points and sits at the centroid of its outermost quarter bin:
    the leaf apex for a pointed tip, the middle of the end edge for a blunt one.
    """
    deg = np.bincount(pair.ravel(), minlength=m)
    mean_geo = np.bincount(comp, geo, minlength=m) / np.maximum(np.bincount(comp, minlength=m), 1)
    other = np.full(m, -1)
    other[pair[:, 0]] = pair[:, 1]
    other[pair[:, 1]] = pair[:, 0]
    ends = np.flatnonzero(deg == 1)
    ends = ends[~np.isin(ends, root_nodes)]
    comp = comp.copy()
    override: dict[int, np.ndarray] = {}
    new_edges = []
    order = np.argsort(comp, kind="stable")
    starts = np.searchsorted(comp[order], np.arange(m + 1))
    nxt = m
    for e in ends:
        members = order[starts[e] : starts[e + 1]]
        if len(members) < 2:
            continue
        g = geo[members]
        if other[e] >= 0 and mean_geo[other[e]] > mean_geo[e]:
            g = -g  # the end lies at the geodesic minimum (a default root)
        far = members[g > np.median(g)]
        if len(far) == 0:
            continue
        comp[far] = nxt
        override[nxt] = pts[members[g >= g.max() - 0.25 * bin_width]].mean(axis=0)
        new_edges.append((int(e), nxt))
        nxt += 1
    if new_edges:
        pair = np.concatenate([pair, np.asarray(new_edges, dtype=pair.dtype)])
    return comp, pair, override, nxt
