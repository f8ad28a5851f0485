"""3D curve skeleton of a plant cluster from geodesic level sets (Zermas et al. 2017, Section III-B, Fig. 6).

The paper skeletonises each cluster with [27]; this is the geodesic level-set
skeleton of Verroust & Lazarus (2000), in six steps (:func:`build_skeleton`):

1. Neighbourhood graph: every point is linked to its ``k`` nearest neighbours
   closer than ``graph_radius`` x the surface sampling (:func:`surface_sampling`:
   the measured spacing, larger on clumped multi-view clouds;
   :func:`~laiflow.geometry._core.graph.neighbourhood_graph`).
2. Geodesic distance from the roots (the stem bases, given by the caller; a
   connected component without one is rooted at an end of its longest geodesic,
   found by a double sweep from its lowest point) by Dijkstra. Each point records
   its nearest root, so a cluster holding several plants gives a forest, one tree
   per root. With ``normal_weight`` ``w > 0`` that nearest root is found on a graph
   whose edges are stretched by ``1 + w (1 - |n_i . n_j|)`` (surface normals,
   :func:`_bend_weighted`), so a leaf lying across another plant's leaf is not
   handed to that plant, and with ``turn_weight`` along ways stretched where they
   turn (:func:`~laiflow.geometry.skeleton.turns.turn_share`, over one bin width):
   beyond a contact a leaf goes with the plant whose way runs straight on along it,
   not with the neighbour whose way turns onto it there. The distances binned below
   are plain geodesics within each tree.
3. Level sets: the geodesic distance is binned (``bin_width``, default
   ``bin_factor`` x the surface sampling); the connected components of each
   (root, bin) set, through graph edges inside it, are the nodes, at the centroid
   of their points. Components of fewer than ``min_node_points`` points join their
   largest neighbour. With several roots a level set does not join across a bend
   of more than :data:`LEVEL_SET_MAX_BEND_DEG` away from the stems (two leaves
   touching at an angle).
4. Edges join nodes that share graph edges (consecutive bins). A hole in a leaf
   splits a level set and merges it again, leaving a small loop that SKF crosses
   on one side.
5. Pruning: a branch from an endpoint to its first intersection shorter than
   ``prune_factor`` intersection half-widths (the largest distance of its points
   from its centroid), or than one bin, is spurious (a blunt tip's corners, a
   notch, a hole's rim) and merges into the intersection. Given roots are never
   pruned.
6. Tips: the last level set's centroid stops up to a bin short of the leaf tip, so
   every endpoint but a given root gets a tip node at the centroid of its points in
   the last quarter bin of geodesic distance (the apex); SKF starts there.

Node kinds follow Fig. 6: endpoint (degree 1), intersection (degree >= 3),
standard (degree 2). The measurements behind ``normal_weight`` and the bend rule
are in ``docs/method.md`` (Skeleton).

References
----------
.. [1] A. Verroust and F. Lazarus, "Extracting skeletal curves from 3D scattered
   data," *The Visual Computer*, vol. 16, no. 1, pp. 15-25, 2000.
.. [2] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the
   leaf area index of crops through the evaluation of 3D models," in *Proc.
   IEEE/RSJ Int. Conf. Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.checks import as_points, check_up
from laiflow.geometry._core.graph import geodesic_from, graph_components, neighbourhood_graph
from laiflow.geometry._core.thinning import thin_to_budget, workers_for
from laiflow.geometry.skeleton.nodes import add_tips, centroids, merge_small, node_pairs, node_radius, prune
from laiflow.geometry.skeleton.turns import turn_share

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
    max_points: int | None = None,
    normal_weight: float = 0.0,
    stem_clearance: float = 0.05,
    shares: np.ndarray | None = None,
    turn_weight: float | None = None,
) -> Skeleton:
    """Geodesic level-set skeleton of one cluster (steps 1-6 of the module docstring).

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres (or any unit consistent with ``spacing``)
        Points of one cluster; not modified.
    up : (3,) array_like of float
        Unit normal of the soil plane, pointing to the plants.
    offset : float
        Plane offset: height above soil is ``points @ up + offset``, unit of ``points``.
    spacing : float
        Measured point spacing (median nearest-neighbour distance), unit of ``points``.
    bin_width : float, optional
        Width of the geodesic level sets, unit of ``points``; default ``bin_factor`` x
        the surface sampling (:func:`surface_sampling`).
    roots : (R, 3) array_like of float, optional
        Root positions (stem feet), unit of ``points``; each becomes the patch of points
        around its nearest point. Components without a root get one at an end of their
        longest geodesic.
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
    max_points : int, optional
        Point budget: a larger cluster is skeletonised on one point per voxel
        (:func:`~laiflow.geometry._core.thinning.thin_to_budget`; the surface sampling
        is then the thinned points') and every point takes the node and geodesic
        distance of its nearest kept point. None: every point.
    normal_weight : float
        Bend stretch ``w`` of the graph that shares points out between several roots
        (step 2); 0 is the plain geodesic and no bend rule (step 3). No effect with one root.
    stem_clearance : float
        Distance in plan from the vertical through a root within which the bend rule
        does not apply (the leaf bases bending off the stem), unit of ``points``.
    shares : (N,) array_like of int, optional
        The root (index into ``roots``) each point's tree is, instead of the nearest root
        (step 2): a known plant labelling, e.g. a synthetic scene's truth, to measure the
        skeleton and segmentation apart from the share-out (``benchmarks/leaf_fates.py``).
        Negative: the nearest root, as without ``shares``.
    turn_weight : float, optional
        Turn stretch of the ways that share points out between several roots (step 2;
        :func:`~laiflow.geometry.skeleton.turns.turn_share`, heading over one bin width);
        default :data:`TURN_WEIGHT`; 0: the nearest root along the bend-stretched graph
        alone. Only with ``normal_weight > 0`` and several roots.

    Returns
    -------
    Skeleton
        Per-point arrays (``point_node``, ``point_geodesic``) have one row per input
        point; ``root_points`` are input rows.

    Notes
    -----
    Exact duplicate points are one location: the skeleton is built on the distinct
    rows, which every copy then follows.

    Examples
    --------
    A straight strip 30 cm long and 3 cm wide (5 mm spacing), rising along x, is a
    chain of nodes between two endpoints:

    >>> x, y = np.meshgrid(np.arange(0, 0.3, 0.005), np.arange(0, 0.03, 0.005))
    >>> strip = np.c_[x.ravel(), y.ravel(), 0.2 * x.ravel()]
    >>> sk = build_skeleton(strip, up=np.array([0.0, 0.0, 1.0]), offset=0.0, spacing=0.005)
    >>> sk.n_nodes, int((sk.kind == ENDPOINT).sum()), int(sk.degree.max())
    (13, 2, 2)
    """
    pts = as_points(points)
    u = check_up(up)
    if not (np.isfinite(spacing) and spacing > 0):
        raise UsageError(f"spacing must be positive, got {spacing}; measure it first (median NN distance)")
    if len(pts) == 0:
        raise InputError("cannot build a skeleton of an empty cluster; drop empty clusters first")
    if bin_width is not None and not (np.isfinite(bin_width) and bin_width > 0):
        raise UsageError(f"bin_width must be positive, got {bin_width}")
    if max_points is not None and max_points < 1:
        raise UsageError(f"max_points must be at least 1, got {max_points}; pass None to use every point")
    turn_weight = TURN_WEIGHT if turn_weight is None else float(turn_weight)
    if not (np.isfinite(turn_weight) and turn_weight >= 0):
        raise UsageError(f"turn_weight must be zero or positive, got {turn_weight}")
    share_of = None
    if shares is not None:
        share_of = np.asarray(shares).astype(np.int64).reshape(-1)
        n_roots = 0 if roots is None else len(np.asarray(roots).reshape(-1, 3))
        if len(share_of) != len(pts) or (share_of >= n_roots).any():
            raise UsageError(
                f"shares must give one root index (below the {n_roots} roots, negative for none) per point "
                f"({len(pts)}), got {len(share_of)} values up to {share_of.max(initial=-1)}"
            )
    opt = _Options(
        up=u,
        offset=float(offset),
        spacing=float(spacing),
        bin_width=bin_width,
        graph_radius=graph_radius,
        bin_factor=bin_factor,
        k=k,
        min_node_points=min_node_points,
        prune_factor=prune_factor,
        normal_weight=float(normal_weight),
        stem_clearance=float(stem_clearance),
        turn_weight=turn_weight,
    )
    # duplicated points (merged scans, SfM output) are one location: node sizes and the
    # merging of small level-set components must not depend on how often a point repeats
    first, inverse = distinct_rows(pts)
    work = pts if first is None else pts[first]
    if share_of is not None and first is not None:
        share_of = share_of[first]
    th = thin_to_budget(work, max_points=max_points, spacing=spacing)
    if th.thinned:
        sk = _skeleton(work[th.keep], roots, opt, None if share_of is None else share_of[th.keep])
        logger.debug("skeleton of %d points built on %d (voxel %.3g)", len(work), len(th.keep), th.voxel_size)
        sk = replace(
            sk,
            point_node=sk.point_node[th.nearest],
            point_geodesic=sk.point_geodesic[th.nearest],
            root_points=th.keep[sk.root_points],
        )
    else:
        sk = _skeleton(work, roots, opt, share_of)
    if first is None:
        return sk
    return replace(
        sk,
        point_node=sk.point_node[inverse],
        point_geodesic=sk.point_geodesic[inverse],
        root_points=first[sk.root_points],
    )


def distinct_rows(pts: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(first row of every distinct location, location of every row), or (None, None) without duplicates.

    Rows are grouped by a 64-bit mix of their coordinates' bits (one int64 sort, not a sort
    of the rows themselves); a hash collision, checked, falls back to the exact row sort.
    """
    c = np.ascontiguousarray(pts, dtype=np.float64) + 0.0  # + 0.0: -0.0 and 0.0 are one location
    b = c.view(np.uint64)
    with np.errstate(over="ignore"):
        x = (b[:, 0] * np.uint64(0x9E3779B97F4A7C15)) ^ (b[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F))
        x ^= b[:, 2] * np.uint64(0x165667B19E3779F9)
        x ^= x >> np.uint64(31)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(29)
    xs = np.sort(x)
    if len(xs) < 2 or (xs[1:] != xs[:-1]).all():
        return None, None  # the common case, one sort
    _, first, inverse = np.unique(x, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    if not np.array_equal(c[first][inverse], c):  # a collision of two distinct locations
        key = c.view(np.dtype((np.void, 24))).ravel()
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        inverse = inverse.ravel()
    return first, inverse


@dataclass(frozen=True)
class _Options:
    """The checked options of :func:`build_skeleton` (lengths in the unit of the points)."""

    up: np.ndarray
    offset: float
    spacing: float
    bin_width: float | None
    graph_radius: float
    bin_factor: float
    k: int
    min_node_points: int
    prune_factor: float
    normal_weight: float
    stem_clearance: float
    turn_weight: float = 0.0


def _skeleton(pts: np.ndarray, roots: np.ndarray | None, opt: _Options, shares: np.ndarray | None = None) -> Skeleton:
    """:func:`build_skeleton` on every point of ``pts`` (checked inputs): steps 1-6 of the module docstring."""
    n = len(pts)
    # one KD-tree of the cluster serves the sampling, the graph and the roots (built once, not three times)
    tree = cKDTree(pts)
    sampling = surface_sampling(pts, opt.spacing, tree=tree)
    bw = float(opt.bin_factor * sampling if opt.bin_width is None else opt.bin_width)
    if not (np.isfinite(bw) and bw > 0):
        raise UsageError(f"bin_width must be positive, got {bw}; check spacing and bin_factor")
    # several plants in the cluster: their points are shared out along a bend-stretched graph
    share = opt.normal_weight > 0 and roots is not None and len(np.asarray(roots).reshape(-1, 3)) > 1 and n > 3
    graph, nearest = _graph(pts, radius=opt.graph_radius * sampling, k=opt.k, normals=share, tree=tree)
    src_pts, root_arr, n_given = _sources(pts, graph, pts @ opt.up + opt.offset, roots, bw, tree=tree)
    geo, root_of, same_tree, edge_cos = _geodesics(
        graph, pts, src_pts, nearest, opt.normal_weight, shares, turn=(opt.turn_weight, bw)
    )
    comp, rows, cols = _level_sets(pts, graph, geo, bw, same_tree, edge_cos, roots, opt)
    comp, pair, m = _prune_spurs(pts, comp, rows, cols, root_arr[:n_given], bw, opt.prune_factor)
    comp, pair, pos_override, m = add_tips(pts, geo, comp, pair, m, comp[root_arr[:n_given]], bw)
    return _assemble(pts, geo, comp, pair, pos_override, m, root_of, root_arr, bw)


def _graph(
    pts: np.ndarray, *, radius: float, k: int, normals: bool, tree: cKDTree | None = None
) -> tuple[sparse.csr_matrix, np.ndarray | None]:
    """Step 1: the neighbourhood graph, and each point's :data:`NORMAL_NEIGHBOURS` nearest when ``normals``."""
    if normals:
        return neighbourhood_graph(pts, radius=radius, k=k, knn=NORMAL_NEIGHBOURS, tree=tree)
    return neighbourhood_graph(pts, radius=radius, k=k, tree=tree), None


def _sources(
    pts: np.ndarray,
    graph: sparse.csr_matrix,
    height: np.ndarray,
    roots: np.ndarray | None,
    bw: float,
    *,
    tree: cKDTree | None = None,
) -> tuple[list[np.ndarray], np.ndarray, int]:
    """Step 2, the roots: the points of each given root, then a default root per component without one.

    A given root is the patch of points within half a bin beyond its nearest point (a stem foot lies
    inside its ring); a component without one is rooted at an end of its longest geodesic
    (:func:`_extremities`). Returns the source points of every root, the lowest of them (the
    root's point, an input row) and how many roots were given.
    """
    n_comp, comp_of = graph_components(graph, symmetric=True)
    src_pts: list[np.ndarray] = []
    if roots is not None:
        r = np.asarray(roots, dtype=np.float64).reshape(-1, 3)
        tree = cKDTree(pts) if tree is None else tree
        d0, _ = tree.query(r)
        for q, d in zip(r, np.atleast_1d(d0)):
            src_pts.append(np.asarray(tree.query_ball_point(q, d + 0.5 * bw), dtype=np.int64))
    n_given = len(src_pts)
    rooted = np.zeros(n_comp, dtype=bool)
    for s in src_pts:
        rooted[comp_of[s]] = True
    src_pts += [np.array([p]) for p in _extremities(graph, comp_of, height, ~rooted)]
    root_arr = np.array([s[0] if len(s) == 1 else s[np.argmin(height[s])] for s in src_pts], dtype=np.int64)
    return src_pts, root_arr, n_given


def _csr_pairs(graph: sparse.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Point edges in CSR order: ``rows[i], cols[i]`` is graph entry ``i`` (both directions of every edge)."""
    rows = np.repeat(np.arange(graph.shape[0], dtype=np.int64), np.diff(graph.indptr))
    return rows, graph.indices.astype(np.int64)


def _geodesics(
    graph: sparse.csr_matrix,
    pts: np.ndarray,
    src_pts: list[np.ndarray],
    nearest: np.ndarray | None,
    weight: float,
    shares: np.ndarray | None = None,
    turn: tuple[float, float] = (0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Step 2, the distances: geodesic distance of every point from its root, and which root that is.

    With ``nearest`` (several plants), the root is the nearest along the bend-stretched graph
    (:func:`_bend_weighted`), its ways stretched where they turn when ``turn`` (weight, heading
    length) has a positive weight (:func:`~laiflow.geometry.skeleton.turns.turn_share`), and the
    distances are plain geodesics within each root's tree.
    With ``shares`` (a root per point, negative for none) those roots replace the nearest.
    Returns the distances (0 where unreachable), the root ordinal of every point, whether each
    graph entry (CSR order) joins two points of one tree, and ``|n_i . n_j|`` of every graph entry
    (None without ``nearest``).
    """
    group = np.concatenate([np.full(len(s), i) for i, s in enumerate(src_pts)])
    sources = np.concatenate(src_pts)
    rows, cols = _csr_pairs(graph)
    edge_cos = None
    if nearest is not None:
        # which root (plant) a point belongs to: across a bend in the surface, as where one
        # plant's leaf lies on another's, the way is longer; geodesics within a plant stay plain
        bent, edge_cos = _bend_weighted(graph, pts, weight, nearest)
        if turn[0] > 0:
            # beyond a contact the way that runs straight on along a leaf is its own plant's
            root_of = turn_share(bent, pts, sources, group, scale=turn[1], weight=turn[0])
        else:
            _, root_of = geodesic_from(bent, sources, group, symmetric=True)
        same_tree = root_of[rows] == root_of[cols]
        geo, _ = geodesic_from(_edges_where(graph, same_tree), sources, group, symmetric=True)
    else:
        geo, root_of = geodesic_from(graph, sources, group, symmetric=True)
        same_tree = root_of[rows] == root_of[cols]
    if shares is not None and (shares >= 0).any():
        # a given share-out: each point in the tree of its given root (the nearest where none;
        # a root's own patch stays its own)
        root_of = np.where(shares >= 0, shares, root_of)
        root_of[sources] = group
        same_tree = root_of[rows] == root_of[cols]
        geo, _ = geodesic_from(_edges_where(graph, same_tree), sources, group, symmetric=True)
    return np.where(np.isfinite(geo), geo, 0.0), root_of, same_tree, edge_cos


def _level_sets(
    pts: np.ndarray,
    graph: sparse.csr_matrix,
    geo: np.ndarray,
    bw: float,
    same_tree: np.ndarray,
    edge_cos: np.ndarray | None,
    roots: np.ndarray | None,
    opt: _Options,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 3: connected components of every (root, bin) level set, small ones merged into a neighbour.

    With ``edge_cos`` (several plants) a level set does not join across a bend of more than
    :data:`LEVEL_SET_MAX_BEND_DEG` farther than ``stem_clearance`` from the vertical through every
    root. Returns the component (node) of every point and the point edges within one tree
    (``rows``, ``cols``), which steps 4-5 join nodes along.
    """
    n = len(pts)
    rows, cols = _csr_pairs(graph)
    level = np.floor(geo / bw).astype(np.int64)
    same = same_tree & (level[rows] == level[cols])
    if edge_cos is not None:
        # nor does a level set run on across a sharp bend (one leaf touching another at an
        # angle) away from the stems: the two are separate nodes, as where they do not touch.
        # Round a stem the leaf bases bend off it and must stay joined to it.
        up = opt.up
        r = np.asarray(roots, dtype=np.float64).reshape(-1, 3)
        plan = lambda x: x - np.outer(x @ up, up)  # noqa: E731
        d, _ = cKDTree(plan(r)).query(plan(pts), distance_upper_bound=opt.stem_clearance, workers=workers_for(n))
        off_stem = ~np.isfinite(d)
        same &= ~((edge_cos <= np.cos(np.deg2rad(LEVEL_SET_MAX_BEND_DEG))) & off_stem[rows] & off_stem[cols])
    sub = sparse.csr_matrix((same.astype(np.int8), graph.indices, graph.indptr), shape=(n, n))
    sub.eliminate_zeros()
    _, comp = graph_components(sub, symmetric=True)
    rows, cols = rows[same_tree], cols[same_tree]
    return merge_small(comp, rows, cols, opt.min_node_points), rows, cols


def _prune_spurs(
    pts: np.ndarray,
    comp: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    given_roots: np.ndarray,
    bw: float,
    prune_factor: float,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Steps 4-5: nodes joined along the point edges, then short spurs merged into their junction.

    The nodes holding ``given_roots`` (input rows of the stem bases) are never pruned. Returns the
    renumbered node of every point, the node pairs (E, 2) and the number of nodes.
    """
    m = int(comp.max()) + 1
    pos, _ = centroids(pts, comp, m)
    radius = node_radius(pts, pos, comp, m)
    pair = node_pairs(comp, rows, cols, m)
    protected = np.zeros(m, dtype=bool)
    protected[comp[given_roots]] = True  # given roots (stem bases) are never pruned
    merged = prune(m, pair, radius, protected, bw, prune_factor, pos)
    _, comp2 = np.unique(merged[comp], return_inverse=True)
    comp = comp2.astype(np.int64).reshape(-1)
    m = int(comp.max()) + 1
    return comp, node_pairs(comp, rows, cols, m), m


def _assemble(
    pts: np.ndarray,
    geo: np.ndarray,
    comp: np.ndarray,
    pair: np.ndarray,
    pos_override: dict[int, np.ndarray],
    m: int,
    root_of: np.ndarray,
    root_arr: np.ndarray,
    bw: float,
) -> Skeleton:
    """The :class:`Skeleton` of the final nodes: positions (tips at their apex), kinds, spacing."""
    pos, _ = centroids(pts, comp, m)
    pos[list(pos_override)] = np.array(list(pos_override.values())).reshape(-1, 3)
    radius = node_radius(pts, pos, comp, m)
    node_geo = np.bincount(comp, geo, minlength=m) / np.maximum(np.bincount(comp, minlength=m), 1)
    node_root = np.zeros(m, dtype=np.int64)
    node_root[comp] = root_of
    edges = pair.astype(np.int64).reshape(-1, 2)
    deg = np.bincount(edges.ravel(), minlength=m)
    kind = np.where(deg <= 1, ENDPOINT, np.where(deg >= 3, INTERSECTION, STANDARD)).astype(np.uint8)
    lengths = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1) if len(edges) else np.array([])
    node_spacing = float(lengths.mean()) if len(lengths) else bw
    logger.debug("skeleton: %d points -> %d nodes, %d edges, %d roots", len(pts), m, len(edges), len(root_arr))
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


#: Neighbours whose principal axes give a point's surface normal in :func:`_bend_weighted`.
NORMAL_NEIGHBOURS = 16

#: In a cluster of several plants, graph edges between points whose surface normals differ
#: by more than this (degrees), farther than ``stem_clearance`` from every stem foot's
#: vertical, do not join a level set into one node (measured in docs/method.md, Skeleton).
LEVEL_SET_MAX_BEND_DEG = 60.0

#: Turn stretch of the ways that share a cluster of several plants out between their stems:
#: a step costs ``1 + TURN_WEIGHT (1 - cos phi)`` times its length, ``phi`` the way's turn over
#: one bin width (:func:`~laiflow.geometry.skeleton.turns.turn_share`; measured in docs/method.md,
#: Skeleton).
TURN_WEIGHT = 10.0


def _bend_weighted(
    graph: sparse.csr_matrix, pts: np.ndarray, weight: float, nearest: np.ndarray
) -> tuple[sparse.csr_matrix, np.ndarray]:
    """The graph with every edge stretched by ``1 + weight (1 - |n_i . n_j|)``.

    ``n`` is the unit surface normal of each point: the least principal axis of its
    nearest points (``nearest``, (N, K) indices, itself included; :data:`NORMAL_NEIGHBOURS`
    in the skeleton). Along one smooth leaf neighbouring normals agree and edges keep about
    their length; where a leaf lies across another the normals differ and the step
    from one to the other costs up to ``1 + weight`` times its length.

    Returns the stretched graph and ``|n_i . n_j|`` of every graph entry (CSR order).
    """
    # float32 about the cluster's centre (1e-7 of its size), centred again per neighbourhood
    x = (pts - pts.mean(axis=0)).astype(np.float32)[nearest]
    x -= x.mean(axis=1, keepdims=True)
    nrm = least_axis(np.matmul(x.transpose(0, 2, 1), x).astype(np.float64)).astype(np.float32)
    cos = np.abs(np.einsum("ij,ij->i", np.repeat(nrm, np.diff(graph.indptr), axis=0), nrm[graph.indices]))
    bent = sparse.csr_matrix(
        (graph.data * (1.0 + weight * (1.0 - cos)), graph.indices.copy(), graph.indptr.copy()), shape=graph.shape
    )
    return bent, cos


def least_axis(cov: np.ndarray) -> np.ndarray:
    """Unit eigenvector of the smallest eigenvalue of each symmetric 3 x 3 matrix in ``cov`` (n, 3, 3).

    Closed form (trigonometric eigenvalues of a symmetric 3 x 3, then the widest
    cross product of two rows of ``cov - lambda I``), vectorised over the matrices instead
    of a stacked ``numpy.linalg.eigh``. Degenerate matrices (a line or a point: no unique
    normal) give some unit vector.
    """
    a = cov
    tr = np.trace(a, axis1=1, axis2=2)
    q = tr / 3.0
    off = a[:, 0, 1] ** 2 + a[:, 0, 2] ** 2 + a[:, 1, 2] ** 2
    p2 = (a[:, 0, 0] - q) ** 2 + (a[:, 1, 1] - q) ** 2 + (a[:, 2, 2] - q) ** 2 + 2.0 * off
    p = np.sqrt(np.maximum(p2 / 6.0, 0.0))
    safe = np.where(p > 0, p, 1.0)
    b = (a - q[:, None, None] * np.eye(3)) / safe[:, None, None]
    det = (
        b[:, 0, 0] * (b[:, 1, 1] * b[:, 2, 2] - b[:, 1, 2] * b[:, 2, 1])
        - b[:, 0, 1] * (b[:, 1, 0] * b[:, 2, 2] - b[:, 1, 2] * b[:, 2, 0])
        + b[:, 0, 2] * (b[:, 1, 0] * b[:, 2, 1] - b[:, 1, 1] * b[:, 2, 0])
    )
    r = np.clip(det / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)  # the smallest eigenvalue
    m = a - lam[:, None, None] * np.eye(3)
    c = np.stack([np.cross(m[:, 0], m[:, 1]), np.cross(m[:, 0], m[:, 2]), np.cross(m[:, 1], m[:, 2])], axis=1)
    size = np.einsum("nki,nki->nk", c, c)
    v = c[np.arange(len(c)), size.argmax(axis=1)]
    norm = np.sqrt(size.max(axis=1))
    out = np.where(norm[:, None] > 0, v / np.where(norm > 0, norm, 1.0)[:, None], np.array([0.0, 0.0, 1.0]))
    return out


def _edges_where(graph: sparse.csr_matrix, keep: np.ndarray) -> sparse.csr_matrix:
    """A copy of the graph with only the entries where ``keep`` (CSR order) is true."""
    out = sparse.csr_matrix(
        (np.where(keep, graph.data, 0.0), graph.indices.copy(), graph.indptr.copy()), shape=graph.shape
    )
    out.eliminate_zeros()
    return out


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
        d, _ = geodesic_from(graph, out, symmetric=True)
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


def surface_sampling(points: np.ndarray, spacing: float, *, tree: cKDTree | None = None) -> float:
    """Effective sampling step of a surface cloud (same unit as ``spacing``).

    ``max(spacing, median 12th-neighbour distance / 2.45)``: equal to the
    median nearest-neighbour spacing on evenly sampled surfaces, larger on
    clumped multi-view reconstructions whose duplicated points make the
    nearest-neighbour distance understate the real sampling of the surface. ``tree``:
    ``cKDTree(points)`` when the caller has it.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 13:
        return float(spacing)
    sample = pts[:: max(1, len(pts) // 20000)]
    d, _ = (cKDTree(pts) if tree is None else tree).query(sample, k=13, workers=-1)
    return float(max(spacing, np.median(d[:, 12]) / _K12_OVER_NN))
