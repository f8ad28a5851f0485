"""Point spacing: the unit every density-dependent default of laiflow is expressed in."""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points

__all__ = ["count_own_neighbors", "point_spacing", "query_own_points", "tree_rank"]

logger = logging.getLogger(__name__)


def tree_rank(tree: cKDTree) -> np.ndarray:
    """Position of every data point of `tree` in the tree's leaf order.

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Built on N points.

    Returns
    -------
    (N,) ndarray of int64
        ``rank[i]`` is where point ``i`` sits in ``tree.indices``. Queries sorted
        by rank visit the tree's leaves in order, so neighbouring queries reuse the
        same tree nodes from cache (timed in ``docs/method.md``, Shared helpers).
    """
    rank = np.empty(tree.n, dtype=np.int64)
    rank[tree.indices] = np.arange(tree.n, dtype=np.int64)
    return rank


def query_own_points(tree: cKDTree, *, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The `k` nearest neighbours of every data point of `tree`, the point itself included.

    The same answer as ``tree.query(tree.data, k=k, workers=-1)`` (identical
    distances; among equidistant neighbours the order may differ), computed in
    the tree's leaf order and scattered back to the input order (see :func:`tree_rank`).

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Built on N points.
    k : int
        Neighbours per point (``<= N``).

    Returns
    -------
    dist : (N, k) ndarray of float
        Distances, in the units of the points, ascending along each row.
    idx : (N, k) ndarray of int
        Row of each neighbour in the tree's data.
    """
    order = tree.indices
    d, i = tree.query(tree.data[order], k=k, workers=-1)
    d, i = d.reshape(len(order), k), i.reshape(len(order), k)
    dist = np.empty_like(d)
    idx = np.empty_like(i)
    dist[order] = d
    idx[order] = i
    return dist, idx


def count_own_neighbors(tree: cKDTree, *, r: float) -> np.ndarray:
    """Number of data points of `tree` within `r` of each of them (itself included), in input order.

    Same as ``tree.query_ball_point(tree.data, r, return_length=True)``, queried
    in leaf order (see :func:`tree_rank`).

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Built on N points.
    r : float
        Radius, in the units of the points (closed ball).

    Returns
    -------
    (N,) ndarray of int
    """
    order = tree.indices
    counts = np.asarray(tree.query_ball_point(tree.data[order], r=r, workers=-1, return_length=True))
    out = np.empty_like(counts)
    out[order] = counts
    return out


def point_spacing(
    points: np.ndarray,
    *,
    k: int = 1,
    sample: int = 20000,
    rng: np.random.Generator | int | None = 0,
) -> float:
    """Median distance from a point to its k-th nearest distinct neighbour.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    k : int
        Which neighbour (1 = nearest).
    sample : int
        Number of query points drawn at random (without replacement); all
        points are used when N <= `sample`. The neighbours are always searched
        in the whole cloud.
    rng : numpy.random.Generator or int or None
        Seeds the sample.

    Returns
    -------
    float
        Spacing, in the units of `points`.

    Notes
    -----
    Duplicated points (common in merged scans and SfM output) do not pull the
    spacing to zero: zero distances are ignored and, for ``k > 1``, the
    neighbours are counted as distinct locations (the k-th neighbour of a
    point on a square grid of step h is at h for k <= 4, h * sqrt(2) for
    5 <= k <= 8, whatever the duplication). Query points with fewer than `k`
    distinct neighbours in the whole cloud are left out.

    Raises
    ------
    ValueError
        If there are fewer than two distinct points or `k` < 1.

    Examples
    --------
    A 10 x 10 grid of 1 cm steps, given once or twice (duplicates do not count):

    >>> x, y = np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01)
    >>> grid = np.c_[x.ravel(), y.ravel(), np.zeros(100)]
    >>> round(point_spacing(grid), 6), round(point_spacing(np.vstack([grid, grid])), 6)
    (0.01, 0.01)
    >>> round(point_spacing(grid, k=5), 6)  # the diagonal neighbour
    0.014142
    """
    pts = as_points(points, min_points=2)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    gen = np.random.default_rng(rng)
    n = len(pts)
    pick = gen.choice(n, size=int(sample), replace=False) if n > sample else None
    # k = 1: skipping zero distances is enough; k > 1: neighbours are distinct locations.
    # A few queries on many points: the cheap unbalanced build is faster overall.
    if k == 1:
        tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)
        query = pts if pick is None else pts[pick[np.argsort(tree_rank(tree)[pick])]]
    else:
        query = pts if pick is None else pts[pick]
        tree = cKDTree(np.unique(pts, axis=0), balanced_tree=False, compact_nodes=False)
    n = tree.n
    result = np.full(len(query), np.nan)
    todo = np.arange(len(query))
    extra = 8
    while todo.size:
        kk = min(k + extra, n)
        dist, _ = tree.query(query[todo], k=kk, workers=-1)
        dist = dist.reshape(len(todo), kk)
        positive = dist > 0.0
        rank = np.cumsum(positive, axis=1)
        hit = positive & (rank == k)
        done = hit.any(axis=1)
        result[todo[done]] = dist[done][hit[done]]
        todo = todo[~done]
        if kk >= n:
            break
        extra *= 4
    result = result[np.isfinite(result)]
    if result.size == 0:
        raise ValueError(f"the cloud has fewer than {k + 1} distinct points; point spacing is undefined")
    spacing = float(np.median(result))
    logger.debug("point spacing (k=%d, %d queries): %.6g", k, result.size, spacing)
    return spacing
