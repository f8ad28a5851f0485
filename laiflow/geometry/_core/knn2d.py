"""Exact k nearest neighbours of every point of a small 2-D set, on a uniform grid (compiled by numba).

A leaf's working set (a few thousand points in its unrolled ``(s, t)``
coordinates) asks for the 13 nearest neighbours of each of its points
(:func:`laiflow.geometry.leaf.working_set.spacing_and_slab`). On a uniform grid of
cells holding about two points each (stored cell by cell) the candidates are
the points of the 5 x 5 cells around a point, gathered once per cell, and the search is exact: rings
of cells are added (for the few points whose k-th neighbour lies farther than that block's edge) until
the k-th distance found is no farther than the nearest cell not yet searched (2.2-5x faster than
building and querying the tree on 1000-3300-point working sets, ``benchmarks/library_choices.py``;
the block per cell, 2.1 -> 1.8 ms on the 1 M-point scene's 3,195-point working sets, the same table).
Distances are computed as cKDTree computes them (``sqrt(dx*dx + dy*dy)``), so
the table is the tree's, row for row (neighbours at exactly the same distance
may come in another order).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["knn_self_2d"]


#: The block search's bound on a query's k-th squared distance, relative to the previous query's
#: (a neighbour: the same or the next cell): candidates within it are ranked, doubled while fewer
#: than k fall inside (speed only: any bound gives the same table; 1.25 fastest of 1.1-1.44).
_GROW = 1.25


@numba.njit(cache=True, nogil=True)
def _reach(
    px: float, py: float, a: int, b: int, r: int, grid: tuple[float, float, float, int, int]
) -> float:  # pragma: no cover - compiled
    """Distance from ``(px, py)`` to the nearest edge of the block of cells within ``r`` of cell ``(a, b)``
    that has cells beyond it (inf if none), less a hair of slack for the rounding of the cells."""
    cell, x0, y0, nx, ny = grid
    reach = np.inf
    if a - r > 0:
        reach = min(reach, px - (x0 + (a - r) * cell))
    if a + r < nx - 1:
        reach = min(reach, x0 + (a + r + 1) * cell - px)
    if b - r > 0:
        reach = min(reach, py - (y0 + (b - r) * cell))
    if b + r < ny - 1:
        reach = min(reach, y0 + (b + r + 1) * cell - py)
    return reach - 1e-9 * cell


@numba.njit(cache=True, nogil=True)
def _ring_cells(a: int, b: int, r: int, nx: int, ny: int, out: np.ndarray) -> int:  # pragma: no cover - compiled
    """The cells of the grid at Chebyshev distance ``r`` from cell ``(a, b)``, row after row, into ``out``
    (room for ``8 r`` or one); their count."""
    m = 0
    for ca in range(max(a - r, 0), min(a + r, nx - 1) + 1):
        edge_a = ca == a - r or ca == a + r
        step = 1 if edge_a else 2 * r
        cb = b - r
        while cb <= b + r:
            if 0 <= cb < ny:
                out[m] = ca * ny + cb
                m += 1
            cb += step if step > 0 else 1
    return m


@numba.njit(cache=True, nogil=True)
def _insert(d2: np.ndarray, ii: np.ndarray, m: int, k: int, dd: float, q: int) -> int:  # pragma: no cover - compiled
    """Put ``(dd, q)`` into the ascending ``d2[:m]``, ``ii[:m]`` (after the entries of equal distance; not at
    all when ``k`` are held and it is no nearer than the ``k``-th); the new count."""
    if m == k and not dd < d2[k - 1]:
        return m
    p = m if m < k else k - 1
    while p > 0 and d2[p - 1] > dd:
        d2[p] = d2[p - 1]
        ii[p] = ii[p - 1]
        p -= 1
    d2[p] = dd
    ii[p] = q
    return m + 1 if m < k else m


@numba.njit(cache=True, nogil=True)
def _ring_search(
    i: int,
    px: float,
    py: float,
    a: int,
    b: int,
    k: int,
    grid: tuple[float, float, float, int, int],
    xs: np.ndarray,
    ys: np.ndarray,
    count: np.ndarray,
    order: np.ndarray,
    d2: np.ndarray,
    ii: np.ndarray,
    dist: np.ndarray,
    idx: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Row ``i`` of the table by rings of cells around its cell ``(a, b)``, each candidate inserted into the
    sorted ``k`` found so far (an equal distance after the earlier one), until the ``k``-th is no farther
    than the nearest cell not yet searched."""
    n = xs.shape[0]
    nx, ny = grid[3], grid[4]
    m = 0  # neighbours found so far (sorted ascending in d2[:m])
    r = 0
    cells = np.empty(8 * max(nx, ny) + 8, np.int64)
    while True:
        for e in range(_ring_cells(a, b, r, nx, ny, cells)):
            c = cells[e]
            for q in range(count[c], count[c + 1]):
                dx = xs[q] - px
                dy = ys[q] - py
                m = _insert(d2, ii, m, k, dx * dx + dy * dy, q)
        done = False
        # every point nearer than the edge of the searched block is found (a side past
        # the grid has no points beyond it)
        if m == k:
            reach = _reach(px, py, a, b, r, grid)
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
    """The table, cell by cell: the points of the 5 x 5 cells around a cell are gathered once, in the ring
    search's order, and each of the cell's points takes its ``k`` nearest among them (those within a bound,
    :data:`_GROW`, inserted in that order), which are its ``k`` nearest when the ``k``-th is no farther than
    the block's edge (else :func:`_ring_search`): the ring search's table, equal distances in its order."""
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
    bx = np.empty(n)  # the block's points
    by = np.empty(n)
    bq = np.empty(n, np.int64)
    dd = np.empty(n)
    sel = np.empty(n, np.int64)
    sd = np.empty(k)
    top = np.empty(k, np.int64)
    cells = np.empty(16, np.int64)
    grid = (cell, x0, y0, nx, ny)
    dk_prev = np.inf
    for c0 in range(nx * ny):
        if count[c0] == count[c0 + 1]:
            continue
        a, b = c0 // ny, c0 % ny
        nc = 0
        for r in range(3):  # rings 0, 1, 2, cells in the ring search's order
            for e in range(_ring_cells(a, b, r, nx, ny, cells)):
                c = cells[e]
                for q in range(count[c], count[c + 1]):
                    bx[nc], by[nc], bq[nc] = xs[q], ys[q], q
                    nc += 1
        covered = a - 2 <= 0 and b - 2 <= 0 and a + 2 >= nx - 1 and b + 2 >= ny - 1
        for qi in range(count[c0], count[c0 + 1]):
            i = order[qi]
            px, py = xs[qi], ys[qi]
            for j in range(nc):
                dx = bx[j] - px
                dy = by[j] - py
                dd[j] = dx * dx + dy * dy
            # the candidates within the bound, in block order (at least k, or all of them)
            thr = dk_prev * dk_prev * _GROW
            while True:
                f = 0
                for j in range(nc):
                    sel[f] = j
                    f += dd[j] <= thr
                if f >= k or f == nc:
                    break
                thr = thr * 2.0 if thr > 1e-300 else np.inf
            m = 0
            for u in range(f):
                m = _insert(sd, top, m, k, dd[sel[u]], sel[u])
            done = False
            if m == k:
                reach = _reach(px, py, a, b, 2, grid)
                done = reach > 0 and sd[k - 1] <= reach * reach
            if not (done or covered):
                _ring_search(i, px, py, a, b, k, grid, xs, ys, count, order, d2, ii, dist, idx)
            else:
                for p in range(m):
                    dist[i, p] = np.sqrt(sd[p])
                    idx[i, p] = order[bq[top[p]]]
                for p in range(m, k):
                    dist[i, p] = np.inf
                    idx[i, p] = n
            dk_prev = dist[i, k - 1]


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
