"""Exact k nearest neighbours of every point of a small 2-D set, on a uniform grid (compiled by numba).

A leaf's working set (a few thousand points in its unrolled ``(s, t)``
coordinates) asks for the 13 nearest neighbours of each of its points
(:func:`laiflow.geometry.leaf.working_set.spacing_and_slab`). On a uniform grid of
cells holding about two points each (stored cell by cell) the candidates are
the points of the 5 x 5 cells around a point, and the search is exact: rings
of cells are added until the k-th distance found is no farther than the
nearest cell not yet searched (2.2-5x faster than building and querying
the tree on 1000-3300-point working sets, ``benchmarks/library_choices.py``).
Distances are computed as cKDTree computes them (``sqrt(dx*dx + dy*dy)``), so
the table is the tree's, row for row (neighbours at exactly the same distance
may come in another order).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["knn_self_2d"]


@numba.njit(cache=True, nogil=True)
def _knn_grid(
    x: np.ndarray,
    y: np.ndarray,
    k: int,
    cell: float,
    x0: float,
    y0: float,
    nx: int,
    ny: int,
    dist: np.ndarray,
    idx: np.ndarray,
) -> None:  # pragma: no cover - compiled
    n = x.shape[0]
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    count = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        a = min(int((x[i] - x0) / cell), nx - 1)
        b = min(int((y[i] - y0) / cell), ny - 1)
        cx[i], cy[i] = a, b
        count[a * ny + b + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    fill = count[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cx[i] * ny + cy[i]
        order[fill[c]] = i
        fill[c] += 1
    xs = np.empty(n)  # the points cell by cell, contiguous
    ys = np.empty(n)
    for q in range(n):
        xs[q], ys[q] = x[order[q]], y[order[q]]
    d2 = np.empty(k)
    ii = np.empty(k, np.int64)
    for qi in range(n):
        i = order[qi]
        px, py = xs[qi], ys[qi]
        a, b = cx[i], cy[i]
        m = 0  # neighbours found so far (sorted ascending in d2[:m])
        worst = np.inf  # d2[k - 1] once k are found
        r = 0
        while True:
            for ca in range(max(a - r, 0), min(a + r, nx - 1) + 1):
                edge_a = ca == a - r or ca == a + r
                step = 1 if edge_a else 2 * r
                cb = b - r
                while cb <= b + r:
                    if 0 <= cb < ny:
                        c = ca * ny + cb
                        for q in range(count[c], count[c + 1]):
                            dx = xs[q] - px
                            dy = ys[q] - py
                            dd = dx * dx + dy * dy
                            if dd < worst or m < k:
                                p = m if m < k else k - 1
                                while p > 0 and d2[p - 1] > dd:
                                    d2[p] = d2[p - 1]
                                    ii[p] = ii[p - 1]
                                    p -= 1
                                d2[p] = dd
                                ii[p] = q
                                if m < k:
                                    m += 1
                                if m == k:
                                    worst = d2[k - 1]
                    cb += step if step > 0 else 1
            done = False
            # every point nearer than the edge of the searched block is found (a side past
            # the grid has no points beyond it); a hair of slack for the rounding of the cells
            if m == k:
                reach = np.inf
                if a - r > 0:
                    reach = min(reach, px - (x0 + (a - r) * cell))
                if a + r < nx - 1:
                    reach = min(reach, x0 + (a + r + 1) * cell - px)
                if b - r > 0:
                    reach = min(reach, py - (y0 + (b - r) * cell))
                if b + r < ny - 1:
                    reach = min(reach, y0 + (b + r + 1) * cell - py)
                reach -= 1e-9 * cell
                done = reach > 0 and d2[k - 1] <= reach * reach
            if not done:
                done = a - r <= 0 and b - r <= 0 and a + r >= nx - 1 and b + r >= ny - 1
            if done:
                break
            r += 1
        for p in range(m):
            dist[i, p] = np.sqrt(d2[p])
            idx[i, p] = order[ii[p]]
        for p in range(m, k):
            dist[i, p] = np.inf
            idx[i, p] = n


def knn_self_2d(st: np.ndarray, k: int, *, per_cell: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours of every point of ``st`` among them (itself first), like
    ``cKDTree(st).query(st, k=k)``.

    Parameters
    ----------
    st : (n, 2) ndarray of float
    k : int
    per_cell : float
        Mean points per grid cell (of the bounding box).

    Returns
    -------
    dist : (n, k) ndarray of float
        Ascending distances (inf, with index ``n``, where fewer than ``k`` points exist).
    idx : (n, k) ndarray of int64

    Examples
    --------
    >>> dist, idx = knn_self_2d(np.array([[0.0, 0.0], [0.0, 1.0], [3.0, 0.0]]), 2)
    >>> dist.tolist(), idx.tolist()
    ([[0.0, 1.0], [0.0, 1.0], [0.0, 3.0]], [[0, 1], [1, 0], [2, 0]])
    """
    p = np.asarray(st, dtype=np.float64)
    n = len(p)
    dist = np.empty((n, k))
    idx = np.empty((n, k), np.int64)
    if n == 0:
        return dist, idx
    x, y = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])
    x0, y0 = float(x.min()), float(y.min())
    wx, wy = float(x.max()) - x0, float(y.max()) - y0
    area = max(wx * wy, 1e-300)
    cell = float(np.sqrt(area * per_cell / n))
    if not np.isfinite(cell) or cell <= 0:
        cell = max(wx, wy, 1e-300)
    cell = max(cell, max(wx, wy) / 4096.0, 1e-300)  # a bounded grid for degenerate (collinear) sets
    nx, ny = int(wx / cell) + 1, int(wy / cell) + 1
    _knn_grid(x, y, int(k), cell, x0, y0, nx, ny, dist, idx)
    return dist, idx
