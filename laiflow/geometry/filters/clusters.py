"""Euclidean cluster extraction: connected components of the radius graph (PCL semantics).

The paper's first segmentation step (Zermas et al. 2017, Section III-B, its [26]) is PCL's
``EuclideanClusterExtraction`` (Rusu 2009; Rusu & Cousins 2011); this gives the
same clusters exactly, without listing every close pair of a dense cloud (:func:`euclidean_clusters`).


The same clusters as Open3D's ``cluster_dbscan(eps=tolerance, min_points=1)``, 2.6-3.2x
faster on a 193 000-point scene (``benchmarks/library_choices.py``).

References
----------
.. [1] R. B. Rusu, "Semantic 3D object maps for everyday manipulation in human living
   environments," Ph.D. dissertation, Technische Universität München, 2009.
.. [2] R. B. Rusu and S. Cousins, "3D is here: Point Cloud Library (PCL)," in *Proc. IEEE
   Int. Conf. Robotics and Automation (ICRA)*, 2011, pp. 1-4.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points
from laiflow.geometry._core.thinning import workers_for
from laiflow.geometry._core.voxel import voxel_index

__all__ = ["euclidean_clusters"]

logger = logging.getLogger(__name__)

#: Points per x-slab whose radius pairs are held in memory at once.
SLAB_POINTS = 1 << 18

#: Nearest neighbours of each cell's first point that join cells in the first pass.
REP_NEIGHBOURS = 8


def _merge(labels: np.ndarray, node: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Union the components of `labels` joined by edges ``(node[pairs[:, 0]], node[pairs[:, 1]])``.

    `labels` (M,) is the component of each graph node, `node` the node of each
    local point the (E, 2) `pairs` refer to. Returns the new (M,) labels.
    """
    local = labels[node]  # component of each local point: one gather per edge end below
    la, lb = local[pairs[:, 0]], local[pairs[:, 1]]
    keep = la != lb
    if not keep.any():
        return labels
    la, lb = la[keep], lb[keep]
    n = len(labels)
    graph = coo_matrix((np.ones(la.size, dtype=np.int8), (la, lb)), shape=(n, n)).tocsr()
    _, comp = connected_components(graph, directed=False)
    return comp.astype(np.int64)[labels]


def euclidean_clusters(points: np.ndarray, *, tolerance: float, min_size: int = 1) -> np.ndarray:
    """Label the connected components of the graph joining points closer than `tolerance`.

    Two points belong to the same cluster when a chain of points links them
    with every step at most `tolerance` long (PCL's ``EuclideanClusterExtraction``).

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    tolerance : float
        Largest step of a chain, in the units of `points` (closed: a step of
        exactly `tolerance` links).
    min_size : int
        Clusters with fewer points get label -1.

    Returns
    -------
    (N,) ndarray of int32
        Cluster labels 0..C-1, 0 the largest; ties are ordered by their lowest
        point index. -1 for points of clusters smaller than `min_size`.

    Notes
    -----
    Exact, in two passes that never list every close pair of a dense cloud:

    1. The points are grouped in cubic cells of side just under
       ``tolerance / sqrt(3)``: all points of a cell are within `tolerance` of
       each other, so a cell is connected. Cells are joined through their
       first points' nearest neighbours (8, closer than `tolerance`, queried
       in KD-tree order): true edges, so these components are pieces of the
       clusters, usually whole clusters already.
    2. Two pieces can only be joined by a pair of points lying in the same or
       adjacent cells of a coarse grid of side `tolerance`. Points whose
       coarse 3 x 3 x 3 neighbourhood holds more than one piece get every
       pair closer than `tolerance` (:meth:`cKDTree.query_pairs`, in x-slabs
       extended by `tolerance` so memory stays bounded), and the pieces those
       pairs join are merged with :func:`scipy.sparse.csgraph.connected_components`.

    The cost is timed in ``docs/method.md`` (Clusters).

    Examples
    --------
    Two 10 x 10 grids of 1 cm steps, 20 cm apart, and a lone point:

    >>> x, y = np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01)
    >>> grid = np.c_[x.ravel(), y.ravel(), np.zeros(100)]
    >>> cloud = np.vstack([grid, grid + [0.3, 0, 0], [[0.6, 0.6, 0.6]]])
    >>> labels = euclidean_clusters(cloud, tolerance=0.015, min_size=5)
    >>> np.bincount(labels[labels >= 0]).tolist(), int(labels[-1])
    ([100, 100], -1)
    """
    pts = as_points(points)
    if not tolerance > 0:
        raise ValueError(f"tolerance must be > 0, got {tolerance}")
    n = len(pts)
    if n == 0:
        return np.zeros(0, dtype=np.int32)
    cell, n_cells = voxel_index(pts, voxel_size=tolerance / np.sqrt(3.0) * (1.0 - 1e-9))
    piece = cell_pieces(pts, cell, n_cells, tolerance)[cell]  # stage 1: (N,) piece of every point
    n_pieces = int(piece.max()) + 1
    labels = np.arange(n_pieces, dtype=np.int64)  # cluster of each piece
    todo = _contested(pts, piece, tolerance) if n_pieces > 1 else np.zeros(0, dtype=np.int64)
    if len(todo):
        sub = pts[todo]
        order = todo[np.argsort(sub[:, 0], kind="stable")]
        xs = pts[order, 0]
        m = len(order)
        for lo in range(0, m, SLAB_POINTS):
            hi = min(lo + SLAB_POINTS, m)
            # core points [lo, hi) plus every point within tolerance beyond the core in x
            stop = int(np.searchsorted(xs, xs[hi - 1] + tolerance, side="right"))
            members = order[lo:stop]
            pairs = cKDTree(pts[members]).query_pairs(tolerance, output_type="ndarray")
            if pairs.size:
                labels = _merge(labels, piece[members], pairs)
            del pairs
    labels = labels[piece]
    # relabel: size descending, ties by lowest index
    _, first, inverse, counts = np.unique(labels, return_index=True, return_inverse=True, return_counts=True)
    order = np.lexsort((first, -counts))
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    out = rank[inverse].astype(np.int32)
    small = counts[inverse] < min_size
    out[small] = -1
    logger.debug(
        "euclidean clusters: %d clusters (%d kept with >= %d points) from %d points, tolerance %g; "
        "%d cell pieces, %d points re-checked",
        counts.size,
        int((counts >= min_size).sum()),
        min_size,
        n,
        tolerance,
        n_pieces,
        len(todo),
    )
    return out


def cell_pieces(pts: np.ndarray, cell: np.ndarray, n_cells: int, tolerance: float) -> np.ndarray:
    """Stage 1: (n_cells,) piece of every cell, joining cells whose first points are near neighbours."""
    first = np.full(n_cells, len(pts), dtype=np.int64)
    np.minimum.at(first, cell, np.arange(len(pts), dtype=np.int64))
    rep = pts[first]
    if n_cells < 2:
        return np.zeros(n_cells, dtype=np.int64)
    kk = min(REP_NEIGHBOURS + 1, n_cells)
    tree = cKDTree(rep)
    order = tree.indices
    bound = float(np.nextafter(tolerance, np.inf))
    dist, idx = tree.query(rep[order], k=kk, distance_upper_bound=bound, workers=workers_for(n_cells))
    ok = dist[:, 1:] <= tolerance
    rows = np.repeat(order, kk - 1)[ok.ravel()]
    cols = idx[:, 1:][ok]
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_cells, n_cells)).tocsr()
    _, comp = connected_components(graph, directed=False)
    return comp.astype(np.int64)


def _contested(pts: np.ndarray, piece: np.ndarray, tolerance: float) -> np.ndarray:
    """Rows whose coarse neighbourhood (3 x 3 x 3 cells of side `tolerance`) holds two pieces or more.

    A pair closer than `tolerance` lies in the same or adjacent coarse cells, so
    a pair joining two pieces has both ends among these rows.
    """
    size = tolerance * (1.0 + 1e-9)
    coarse, m = voxel_index(pts, voxel_size=size)
    order = np.argsort(coarse, kind="stable")
    starts = np.searchsorted(coarse[order], np.arange(m))
    lo_piece = np.minimum.reduceat(piece[order], starts)
    hi_piece = np.maximum.reduceat(piece[order], starts)
    ijk = np.floor((pts[order[starts]] - pts.min(axis=0)) / size).astype(np.int64) + 1
    dims = ijk.max(axis=0) + 2
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]  # ascending: voxels are numbered in grid order
    near_lo, near_hi = lo_piece.copy(), hi_piece.copy()
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if dx == dy == dz == 0:
                    continue
                target = key + (dx * dims[1] + dy) * dims[2] + dz
                at = np.minimum(np.searchsorted(key, target), m - 1)
                hit = np.flatnonzero(key[at] == target)
                near_lo[hit] = np.minimum(near_lo[hit], lo_piece[at[hit]])
                near_hi[hit] = np.maximum(near_hi[hit], hi_piece[at[hit]])
    contested = near_lo != near_hi
    return np.flatnonzero(contested[coarse])
