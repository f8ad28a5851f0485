"""3D curve skeleton of a plant cluster from geodesic level sets.

Method (in the spirit of Verroust & Lazarus 2000, "Extracting skeletal
curves from 3D scattered data", the family of [27] in Zermas et al. 2017):

1. Neighbourhood graph: every point is linked to its nearest neighbours
   closer than ``graph_radius`` x the surface sampling
   (:func:`surface_sampling`: the measured spacing, corrected upward for
   clumped multi-view clouds; :mod:`laiflow.geometry.graph`).
2. Geodesic distance from the root(s) (stem bases near the soil, given by
   the caller; a connected component without one is rooted at an end of its
   longest geodesic, found by a double sweep from its lowest point) by Dijkstra. Each point also
   records which root it is nearest to, so the skeleton of a cluster holding
   several plants is a forest with one tree per root.
3. Level sets: geodesic distance is binned (``bin_width``, default
   ``bin_factor`` x the surface sampling). Connected components of each (root, bin) level set, through
   graph edges inside the set, become nodes at the centroid of their points.
   Components of fewer than ``min_node_points`` points are merged into their
   largest neighbour so noise cannot create nodes.
4. Edges join components that share graph edges (consecutive bins). Holes in
   a leaf split a level set in two and merge it again: they leave a small
   loop, which SKF crosses on one side (the other side joins the same leaf).
5. Pruning: a branch from an endpoint to its first intersection that is
   shorter than ``prune_factor`` times the half-width of the intersection
   (the largest distance of its points from its centroid) or than one bin is
   spurious (the corners of a blunt tip, a notch, the rim of a hole); its
   points are merged into the intersection. Given roots are never pruned
   (a default root, the lowest point, may lie mid-leaf and leave a stub).
6. Tips: the level-set centroid of a leaf's last bin stops up to one bin
   short of the tip, so every non-root endpoint gets an extra node at the
   centroid of its points in the last quarter bin of geodesic distance (the
   apex); the far half of the endpoint's points belong to it. SKF starts there.

Node kinds follow Fig. 6 of the paper: endpoint (degree 1), intersection
(degree >= 3), standard (degree 2).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError
from laiflow.geometry.graph import (
    as_points,
    check_up,
    geodesic_from,
    graph_components,
    neighbourhood_graph,
)

__all__ = ["ENDPOINT", "INTERSECTION", "STANDARD", "Skeleton", "build_skeleton", "surface_sampling"]

logger = logging.getLogger(__name__)

STANDARD, ENDPOINT, INTERSECTION = 0, 1, 2


@dataclass(frozen=True)
class Skeleton:
    """A curve skeleton: nodes (centroids of point groups) joined by edges.

    Attributes
    ----------
    nodes : (M, 3) ndarray of float
        Node positions, same unit as the input points.
    edges : (E, 2) ndarray of int64
        Node index pairs, ``edges[:, 0] < edges[:, 1]``.
    kind : (M,) ndarray of uint8
        0 standard (degree 2), 1 endpoint (degree 1), 2 intersection (degree >= 3).
        Isolated nodes (degree 0) are endpoints.
    point_node : (N,) ndarray of int64
        Node represented by every input point.
    node_spacing : float
        Mean edge length (input unit); the unit SKF works in.
    point_geodesic : (N,) ndarray of float
        Geodesic distance of each point to its root (input unit).
    node_geodesic : (M,) ndarray of float
        Mean geodesic distance of each node's points.
    node_root : (M,) ndarray of int64
        Ordinal of the root whose tree holds each node.
    root_nodes : (R,) ndarray of int64
        Node holding each root.
    root_points : (R,) ndarray of int64
        Input point used as each root.
    node_radius : (M,) ndarray of float
        Largest distance of a node's points from its centroid (input unit).
    bin_width : float
        Geodesic level-set width used (input unit).
    """

    nodes: np.ndarray
    edges: np.ndarray
    kind: np.ndarray
    point_node: np.ndarray
    node_spacing: float
    point_geodesic: np.ndarray
    node_geodesic: np.ndarray
    node_root: np.ndarray
    root_nodes: np.ndarray
    root_points: np.ndarray
    node_radius: np.ndarray
    bin_width: float
    _adj: list = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_adj", _adjacency(len(self.nodes), self.edges))

    @property
    def n_nodes(self) -> int:
        """Number of nodes M."""
        return len(self.nodes)

    @property
    def degree(self) -> np.ndarray:
        """(M,) number of graph neighbours of each node."""
        return np.array([len(a) for a in self._adj], dtype=np.int64)

    def neighbours(self, node: int) -> np.ndarray:
        """Indices of the nodes joined to ``node`` by an edge."""
        return self._adj[node]


def _adjacency(m: int, edges: np.ndarray) -> list[np.ndarray]:
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    both = np.concatenate([e, e[:, ::-1]])
    both = both[np.argsort(both[:, 0], kind="stable")]
    starts = np.searchsorted(both[:, 0], np.arange(m + 1))
    return [both[starts[i] : starts[i + 1], 1] for i in range(m)]


def _centroids(points: np.ndarray, label: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    count = np.bincount(label, minlength=m).astype(np.float64)
    c = np.stack([np.bincount(label, points[:, a], minlength=m) for a in range(3)], axis=1)
    return c / np.maximum(count, 1)[:, None], count


def _merge_small(comp: np.ndarray, rows: np.ndarray, cols: np.ndarray, min_pts: int) -> np.ndarray:
    """Merge components smaller than ``min_pts`` into their largest neighbour."""
    for _ in range(3):
        size = np.bincount(comp)
        small = size[comp[rows]] < min_pts
        cand = small & (comp[rows] != comp[cols])
        if not cand.any():
            break
        a, b = comp[rows[cand]], comp[cols[cand]]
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


def _prune(
    m: int,
    edges: np.ndarray,
    radius: np.ndarray,
    protected: np.ndarray,
    min_length: float,
    factor: float,
    pos: np.ndarray,
) -> np.ndarray:
    """Return (M,) map of every node to the node it is merged into."""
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


def build_skeleton(
    points: np.ndarray,
    *,
    up: np.ndarray,
    offset: float,
    spacing: float,
    bin_width: float | None = None,
    roots: np.ndarray | None = None,
    graph_radius: float = 4.0,
    bin_factor: float = 6.0,
    k: int = 12,
    min_node_points: int = 4,
    prune_factor: float = 1.5,
) -> Skeleton:
    """Geodesic level-set skeleton of one cluster (see the module docstring).

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres (or any unit consistent with ``spacing``)
        Points of one cluster; not modified.
    up : (3,) array_like of float
        Unit normal of the soil plane, pointing to the plants.
    offset : float
        Plane offset: height above soil is ``points @ up + offset``.
    spacing : float
        Measured point spacing (median nearest-neighbour distance), same unit.
    bin_width : float, optional
        Width of the geodesic level sets; default ``bin_factor`` x the
        surface sampling (:func:`surface_sampling`).
    roots : (R, 3) array_like of float, optional
        Root positions (stem bases); each is snapped to its nearest point.
        Connected components without a root are rooted at an end of their
        longest geodesic (double sweep from their lowest point).
    graph_radius : float
        Longest graph edge, in multiples of the surface sampling.
    bin_factor : float
        Default level-set width, in multiples of the surface sampling.
    k : int
        Nearest neighbours per point in the graph.
    min_node_points : int
        Level-set components with fewer points are merged into a neighbour.
    prune_factor : float
        Branches shorter than this many intersection half-widths are pruned.

    Returns
    -------
    Skeleton
    """
    pts = as_points(points)
    u = check_up(up)
    if not (np.isfinite(spacing) and spacing > 0):
        raise UsageError(f"spacing must be positive, got {spacing}; measure it first (median NN distance)")
    n = len(pts)
    if n == 0:
        raise InputError("cannot build a skeleton of an empty cluster; drop empty clusters first")
    sampling = surface_sampling(pts, spacing)
    bw = float(bin_factor * sampling if bin_width is None else bin_width)
    if not (np.isfinite(bw) and bw > 0):
        raise UsageError(f"bin_width must be positive, got {bin_width}")
    height = pts @ u + float(offset)

    graph = neighbourhood_graph(pts, radius=graph_radius * sampling, k=k)
    n_comp, comp_of = graph_components(graph)

    tree = cKDTree(pts)
    src_pts: list[np.ndarray] = []
    if roots is not None:
        r = np.asarray(roots, dtype=np.float64).reshape(-1, 3)
        for q in r:
            # a root is the patch of points around it (a stem foot lies inside its ring)
            d0, _ = tree.query(q)
            src_pts.append(np.asarray(tree.query_ball_point(q, d0 + 0.5 * bw), dtype=np.int64))
    n_given = len(src_pts)
    rooted = np.zeros(n_comp, dtype=bool)
    for s in src_pts:
        rooted[comp_of[s]] = True
    src_pts += [np.array([p]) for p in _extremities(graph, comp_of, height, ~rooted)]
    root_arr = np.array([s[0] if len(s) == 1 else s[np.argmin(height[s])] for s in src_pts], dtype=np.int64)
    group = np.concatenate([np.full(len(s), i) for i, s in enumerate(src_pts)])
    geo, root_of = geodesic_from(graph, np.concatenate(src_pts), group)
    geo = np.where(np.isfinite(geo), geo, 0.0)
    level = np.floor(geo / bw).astype(np.int64)

    coo = graph.tocoo()
    rows, cols = coo.row.astype(np.int64), coo.col.astype(np.int64)
    same = (level[rows] == level[cols]) & (root_of[rows] == root_of[cols])
    sub = sparse.coo_matrix((np.ones(int(same.sum())), (rows[same], cols[same])), shape=(n, n))
    _, comp = connected_components(sub, directed=False)
    keep_tree = root_of[rows] == root_of[cols]
    rows, cols = rows[keep_tree], cols[keep_tree]
    comp = _merge_small(comp, rows, cols, min_node_points)
    m = int(comp.max()) + 1

    pos, _ = _centroids(pts, comp, m)
    radius = _node_radius(pts, pos, comp, m)
    pair = np.stack([comp[rows], comp[cols]], axis=1)
    pair = np.unique(np.sort(pair[pair[:, 0] != pair[:, 1]], axis=1), axis=0)

    protected = np.zeros(m, dtype=bool)
    protected[comp[root_arr[:n_given]]] = True  # given roots (stem bases) are never pruned
    merged = _prune(m, pair, radius, protected, bw, prune_factor, pos)
    _, comp2 = np.unique(merged[comp], return_inverse=True)
    comp = comp2.astype(np.int64)
    m = int(comp.max()) + 1
    pair = np.stack([comp[rows], comp[cols]], axis=1)
    pair = np.unique(np.sort(pair[pair[:, 0] != pair[:, 1]], axis=1), axis=0)
    comp, pair, pos_override, m = _add_tips(pts, geo, comp, pair, m, comp[root_arr[:n_given]], bw)

    pos, _ = _centroids(pts, comp, m)
    pos[list(pos_override)] = np.array(list(pos_override.values())).reshape(-1, 3)
    radius = _node_radius(pts, pos, comp, m)
    node_geo = np.bincount(comp, geo, minlength=m) / np.maximum(np.bincount(comp, minlength=m), 1)
    node_root = np.zeros(m, dtype=np.int64)
    node_root[comp] = root_of
    edges = pair.astype(np.int64).reshape(-1, 2)
    deg = np.bincount(edges.ravel(), minlength=m)
    kind = np.where(deg <= 1, ENDPOINT, np.where(deg >= 3, INTERSECTION, STANDARD)).astype(np.uint8)
    lengths = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1) if len(edges) else np.array([])
    node_spacing = float(lengths.mean()) if len(lengths) else bw
    logger.debug("skeleton: %d points -> %d nodes, %d edges, %d roots", n, m, len(edges), len(root_arr))
    return Skeleton(
        nodes=pos,
        edges=edges,
        kind=kind,
        point_node=comp,
        node_spacing=node_spacing,
        point_geodesic=geo,
        node_geodesic=node_geo,
        node_root=node_root,
        root_nodes=comp[root_arr],
        root_points=root_arr,
        node_radius=radius,
        bin_width=bw,
    )


def _extremities(graph: sparse.csr_matrix, comp_of: np.ndarray, height: np.ndarray, todo: np.ndarray) -> list[int]:
    """Default root of every component in ``todo``: an end of its longest geodesic.

    Double sweep: from the lowest point go to the farthest point ``b``, and
    from ``b`` to the farthest point ``c``, which is returned. An interior
    root (the lowest point of a flat leaf lies anywhere on it) would make
    concentric level sets and a kinked skeleton there.
    """
    order = np.lexsort((height, comp_of))
    first = np.r_[True, comp_of[order][1:] != comp_of[order][:-1]]
    lowest = order[first]
    lowest = lowest[todo[comp_of[lowest]]]
    if not len(lowest):
        return []
    out = lowest.copy()
    for _ in range(2):
        d, _ = geodesic_from(graph, out)
        d = np.where(np.isfinite(d), d, -1.0)
        o = np.lexsort((-d, comp_of))
        f = np.r_[True, comp_of[o][1:] != comp_of[o][:-1]]
        far = o[f]
        far_of = dict(zip(comp_of[far].tolist(), far.tolist()))
        out = np.array([far_of[c] for c in comp_of[out].tolist()])
    return [int(p) for p in out]


#: On a uniformly sampled surface the 12th nearest neighbour lies ~2.45 NN
#: spacings away (jittered grid or Poisson disc sampling alike).
_K12_OVER_NN = 2.45


def surface_sampling(points: np.ndarray, spacing: float) -> float:
    """Effective sampling step of a surface cloud (same unit as ``spacing``).

    ``max(spacing, median 12th-neighbour distance / 2.45)``: equal to the
    median nearest-neighbour spacing on evenly sampled surfaces, larger on
    clumped multi-view reconstructions whose duplicated points make the
    nearest-neighbour distance understate the real sampling of the surface.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 13:
        return float(spacing)
    sample = pts[:: max(1, len(pts) // 20000)]
    d, _ = cKDTree(pts).query(sample, k=13, workers=-1)
    return float(max(spacing, np.median(d[:, 12]) / _K12_OVER_NN))


def _node_radius(pts: np.ndarray, pos: np.ndarray, comp: np.ndarray, m: int) -> np.ndarray:
    d = np.linalg.norm(pts - pos[comp], axis=1)
    r = np.zeros(m)
    np.maximum.at(r, comp, d)
    return r


def _add_tips(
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
