"""Euclidean cluster extraction: connected components of the radius graph (PCL semantics)."""

from __future__ import annotations

import logging

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from laiflow.geometry.spacing import as_points
from laiflow.geometry.voxel import voxel_index

__all__ = ["euclidean_clusters"]

logger = logging.getLogger(__name__)

#: Points per x-slab whose radius pairs are held in memory at once.
_SLAB_POINTS = 1 << 18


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
    The points are first grouped in cubic cells of side just under
    ``tolerance / sqrt(3)``: all points of a cell are within `tolerance` of
    each other, so a cell is connected and the graph is built on cells, with
    only the pairs joining two cells as edges (about 8 times cheaper to
    merge than the point graph). The points are sorted along x and cut into
    slabs; each slab, extended by `tolerance` beyond its end, gets its own
    :meth:`cKDTree.query_pairs`, so every pair closer than `tolerance` is seen
    (the graph is exact, not a k-NN approximation) while memory stays
    bounded. Components are merged slab by slab with
    :func:`scipy.sparse.csgraph.connected_components`.
    """
    pts = as_points(points)
    if not tolerance > 0:
        raise ValueError(f"tolerance must be > 0, got {tolerance}")
    n = len(pts)
    if n == 0:
        return np.zeros(0, dtype=np.int32)
    cell, n_cells = voxel_index(pts, voxel_size=tolerance / np.sqrt(3.0) * (1.0 - 1e-9))
    labels = np.arange(n_cells, dtype=np.int64)  # component of each cell
    order = np.argsort(pts[:, 0], kind="stable")
    xs = pts[order, 0]
    for lo in range(0, n, _SLAB_POINTS):
        hi = min(lo + _SLAB_POINTS, n)
        # core points [lo, hi) plus every point within tolerance beyond the core in x
        stop = int(np.searchsorted(xs, xs[hi - 1] + tolerance, side="right"))
        members = order[lo:stop]
        pairs = cKDTree(pts[members]).query_pairs(tolerance, output_type="ndarray")
        if pairs.size:
            labels = _merge(labels, cell[members], pairs)
        del pairs
    labels = labels[cell]
    # relabel: size descending, ties by lowest index
    _, first, inverse, counts = np.unique(labels, return_index=True, return_inverse=True, return_counts=True)
    order = np.lexsort((first, -counts))
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    out = rank[inverse].astype(np.int32)
    small = counts[inverse] < min_size
    out[small] = -1
    logger.debug(
        "euclidean clusters: %d clusters (%d kept with >= %d points) from %d points, tolerance %g",
        counts.size, int((counts >= min_size).sum()), min_size, n, tolerance,
    )
    return out
