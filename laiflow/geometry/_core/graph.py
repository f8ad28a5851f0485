"""Neighbourhood graphs over point clouds and geodesic distances on them.

Shared helpers of the skeleton, SKF and stem modules. The neighbourhood graph
links every point to its ``k`` nearest neighbours closer than ``radius``
(symmetrised), weighted by Euclidean length, so shortest paths on it
approximate geodesic distances on the sampled surface.
"""

from __future__ import annotations

import logging

import numba
import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from laiflow.errors import UsageError
from laiflow.geometry._core.checks import as_points
from laiflow.geometry._core.thinning import workers_for

__all__ = [
    "geodesic_from",
    "graph_components",
    "neighbourhood_graph",
    "pair_components",
]

logger = logging.getLogger(__name__)


def neighbourhood_graph(
    points: np.ndarray, *, radius: float, k: int = 12, knn: int = 0, tree: cKDTree | None = None
) -> sparse.csr_matrix | tuple[sparse.csr_matrix, np.ndarray]:
    """Symmetric kNN graph with a distance cap.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        Coordinates, any length unit.
    radius : float
        Longest edge, same unit as ``points``.
    k : int
        Neighbours queried per point (the graph is then symmetrised).
    knn : int
        Also return the ``knn`` nearest points of every point (itself first, no
        distance cap), from the same query: (N, knn) int64 indices.
    tree : cKDTree, optional
        ``cKDTree(points)`` already built by the caller (the same answers, one build less).

    Returns
    -------
    (N, N) scipy.sparse.csr_matrix of float
        Edge lengths, symmetric (pass ``symmetric=True`` to :func:`geodesic_from`
        and :func:`graph_components` to skip their transposes); zero-length
        edges (duplicate points) get a tiny positive length so that they stay edges.
        With ``knn``: ``(graph, nearest)``.

    Notes
    -----
    The points are queried in the KD-tree's leaf order (see
    :func:`laiflow.geometry._core.spacing.tree_rank`), small clouds on one thread.

    Examples
    --------
    Five points 1 cm apart on a line, linked to their neighbours within 1.5 cm:

    >>> line = np.c_[np.arange(5) * 0.01, np.zeros(5), np.zeros(5)]
    >>> g = neighbourhood_graph(line, radius=0.015, k=2)
    >>> g.nnz, round(float(g.sum()), 6)  # 4 edges, both directions
    (8, 0.08)
    """
    pts = as_points(points)
    n = len(pts)
    if radius <= 0 or not np.isfinite(radius):
        raise UsageError(f"graph radius must be positive and finite, got {radius}")
    if n < 2:
        return sparse.csr_matrix((n, n))
    kk = int(min(max(k, 1) + 1, n))
    tree = cKDTree(pts) if tree is None else tree
    order = tree.indices
    nearest = None
    if knn > 0:
        # one uncapped query serves both: the graph keeps the first kk within the radius
        kq = int(min(max(kk, knn), n))
        dist, idx = tree.query(pts[order], k=kq, workers=workers_for(n))
        nearest = np.empty((n, min(knn, kq)), dtype=np.int64)
        nearest[order] = idx[:, :knn]
        dist, idx = dist[:, :kk].copy(), idx[:, :kk].copy()
        far = dist > radius
        dist[far], idx[far] = np.inf, n
    else:
        dist, idx = tree.query(pts[order], k=kk, distance_upper_bound=radius, workers=workers_for(n))
    dist, idx = dist[:, 1:], idx[:, 1:]
    ok = np.isfinite(dist)
    rows = np.repeat(order, kk - 1)[ok.ravel()]
    cols = idx[ok]
    w = np.maximum(dist[ok], radius * 1e-9)
    g = sparse.coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    g = g.maximum(g.T).tocsr()
    return g if nearest is None else (g, nearest)


def graph_components(graph: sparse.spmatrix, *, symmetric: bool = False) -> tuple[int, np.ndarray]:
    """Connected components of an undirected graph: ``(count, (N,) label)``.

    ``symmetric=True`` (a graph equal to its transpose, as :func:`neighbourhood_graph`'s)
    skips the transpose an undirected search builds; the labels are the same
    (components numbered in the order of their lowest point index).
    """
    if not symmetric:
        return connected_components(graph, directed=False)
    # a compiled search along the rows (every stored entry an edge, as scipy's), components
    # numbered by their lowest point as the undirected search numbers them: the same labels
    g = sparse.csr_matrix(graph)
    count, lab = _label_components(g.indptr.astype(np.int64), g.indices.astype(np.int64), g.shape[0])
    return int(count), lab


@numba.njit(cache=True, nogil=True)
def _label_components(indptr, indices, n):  # pragma: no cover - compiled
    """Component of every node of a symmetric CSR graph, numbered in the order of their lowest node."""
    lab = np.full(n, -1, dtype=np.int32)
    stack = np.empty(n, dtype=np.int64)
    count = 0
    for s in range(n):
        if lab[s] >= 0:
            continue
        lab[s] = count
        top = 1
        stack[0] = s
        while top > 0:
            top -= 1
            p = stack[top]
            for j in range(indptr[p], indptr[p + 1]):
                q = indices[j]
                if lab[q] < 0:
                    lab[q] = count
                    stack[top] = q
                    top += 1
        count += 1
    return count, lab


def pair_components(n: int, pairs: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of ``n`` nodes joined by the undirected ``pairs`` ((E, 2) node indices).

    The labels of ``connected_components(coo_matrix((ones, pairs.T), (n, n)), directed=False)``
    (components numbered in the order of their lowest node), from a compiled union-find on the
    pairs, without building the matrix: ``(count, (n,) int32 label)``.

    Examples
    --------
    >>> pair_components(5, np.array([[3, 1], [4, 0]]))
    (3, array([0, 1, 2, 1, 0], dtype=int32))
    """
    e = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    count, lab = _union_labels(int(n), e)
    return int(count), lab


@numba.njit(cache=True, nogil=True)
def _union_labels(n, pairs):  # pragma: no cover - compiled
    parent = np.arange(n)
    for i in range(len(pairs)):
        a, b = pairs[i, 0], pairs[i, 1]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            if a < b:
                parent[b] = a
            else:
                parent[a] = b
    lab = np.empty(n, dtype=np.int32)
    root_lab = np.full(n, -1, dtype=np.int64)
    count = 0
    for v in range(n):
        r = v
        while parent[r] != r:
            r = parent[r]
        if root_lab[r] < 0:
            root_lab[r] = count
            count += 1
        lab[v] = root_lab[r]
    return count, lab


def geodesic_from(
    graph: sparse.spmatrix, sources: np.ndarray, group: np.ndarray | None = None, *, symmetric: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic distance to the nearest source along the graph.

    Parameters
    ----------
    graph : (N, N) sparse matrix
        Edge lengths.
    sources : (S,) ndarray of int
        Point indices of the sources.
    group : (S,) ndarray of int, optional
        Label of each source (several points may form one source); default
        ``arange(S)``.
    symmetric : bool
        The graph equals its transpose (as :func:`neighbourhood_graph`'s): the
        search follows its rows directly instead of building the transpose an
        undirected search needs (same distances).

    Returns
    -------
    dist : (N,) ndarray of float
        Length of the shortest path to the nearest source (inf if unreachable).
    nearest : (N,) ndarray of int
        ``group`` of that source, -1 if unreachable.

    Examples
    --------
    >>> line = np.c_[np.arange(5) * 0.01, np.zeros(5), np.zeros(5)]
    >>> dist, nearest = geodesic_from(neighbourhood_graph(line, radius=0.015), np.array([0, 4]), symmetric=True)
    >>> np.round(dist, 3).tolist(), nearest.tolist()
    ([0.0, 0.01, 0.02, 0.01, 0.0], [0, 0, 0, 1, 1])
    """
    src = np.asarray(sources, dtype=np.int64).reshape(-1)
    n = graph.shape[0]
    if src.size == 0:
        return np.full(n, np.inf), np.full(n, -1, dtype=np.int64)
    dist, _, origin = dijkstra(graph, directed=symmetric, indices=src, return_predecessors=True, min_only=True)
    ordinal = np.full(n, -1, dtype=np.int64)
    reached = origin >= 0
    # several sources may share a point; map point index back to its first ordinal
    order = np.argsort(src, kind="stable")
    pos = np.searchsorted(src[order], origin[reached])
    ordinal[reached] = order[pos]
    if group is not None:
        g = np.asarray(group, dtype=np.int64).reshape(-1)
        ordinal[reached] = g[ordinal[reached]]
    return dist, ordinal
