"""2-D Delaunay triangulation of a leaf's unrolled points, compiled (numba), with qhull as the fallback.

:func:`laiflow.geometry.leaf.outline.leaf_outline` triangulates a few thousand
points in ``(s, t)``. This is the incremental Bowyer-Watson algorithm [1]_ [2]_
with ghost triangles (Shewchuk's formulation: a triangle ``(u, w, ghost)`` on
every hull edge, "in its circumcircle" when left of ``u -> w``), points inserted
in a snake order of grid cells so each walk to the next point is short; it
replaces qhull (``scipy.spatial.Delaunay``, a 3-D convex hull of the lifted
points) where that would decide the same.

The predicates are plain floating point with Shewchuk's static error bounds [3]_:
a test too close to call (four nearly cocircular points, a point nearly on a
hull edge), a duplicated point, or a triangle count off ``2 n - 2 - h``
returns None and the caller uses qhull, so the answer is always a Delaunay
triangulation of the points, and the same one as qhull's wherever it is
unique (points in general position). Triangles come in another order (and
may be oriented otherwise) than qhull's, so areas summed over them differ by
float rounding (``docs/method.md``, Shared helpers).


Against ``scipy.spatial.Delaunay`` on unrolled maize blades of 1000-3300 points:
6-16x faster, the same triangles (``benchmarks/library_choices.py``,
``docs/library-choices.md``).

References
----------
.. [1] A. Bowyer, "Computing Dirichlet tessellations," *The Computer Journal*,
   vol. 24, no. 2, pp. 162-166, 1981.
.. [2] D. F. Watson, "Computing the n-dimensional Delaunay tessellation with
   application to Voronoi polytopes," *The Computer Journal*, vol. 24, no. 2,
   pp. 167-172, 1981.
.. [3] J. R. Shewchuk, "Adaptive precision floating-point arithmetic and fast
   robust geometric predicates," *Discrete & Computational Geometry*, vol. 18,
   no. 3, pp. 305-363, 1997.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["delaunay"]

_EPS = 2.0**-53
_CCW_BOUND = (3.0 + 16.0 * _EPS) * _EPS
_ICC_BOUND = (10.0 + 96.0 * _EPS) * _EPS


@numba.njit(cache=True, nogil=True)
def _orient(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float
) -> tuple[float, bool]:  # pragma: no cover - compiled
    """Twice the signed area of (a, b, c) (> 0: counter-clockwise), and whether its sign is certain."""
    left = (ax - cx) * (by - cy)
    right = (ay - cy) * (bx - cx)
    det = left - right
    return det, abs(det) > _CCW_BOUND * (abs(left) + abs(right))


@numba.njit(cache=True, nogil=True)
def _incircle(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> tuple[float, bool]:  # pragma: no cover - compiled
    """> 0 when d is inside the circle through the counter-clockwise (a, b, c), and whether the sign is certain."""
    adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
    bc, cb = bdx * cdy, cdx * bdy
    ca, ac = cdx * ady, adx * cdy
    ab, ba = adx * bdy, bdx * ady
    alift = adx * adx + ady * ady
    blift = bdx * bdx + bdy * bdy
    clift = cdx * cdx + cdy * cdy
    det = alift * (bc - cb) + blift * (ca - ac) + clift * (ab - ba)
    perm = (abs(bc) + abs(cb)) * alift + (abs(ca) + abs(ac)) * blift + (abs(ab) + abs(ba)) * clift
    return det, abs(det) > _ICC_BOUND * perm


@numba.njit(cache=True, nogil=True)
def _conflict(
    v: np.ndarray, t: int, x: np.ndarray, y: np.ndarray, px: float, py: float
) -> tuple[bool, bool]:  # pragma: no cover - compiled
    """Whether point p is in the circumcircle of triangle t (a ghost's: beyond its hull edge), and whether that
    is certain."""
    a, b, c = v[t, 0], v[t, 1], v[t, 2]
    if a >= 0 and b >= 0 and c >= 0:
        det, ok = _incircle(x[a], y[a], x[b], y[b], x[c], y[c], px, py)
        return det > 0, ok
    # the solid edge u -> w of the ghost, in the triangle's order
    if c < 0:
        u, w = a, b
    elif a < 0:
        u, w = b, c
    else:
        u, w = c, a
    det, ok = _orient(x[u], y[u], x[w], y[w], px, py)
    return det > 0, ok


@numba.njit(cache=True, nogil=True)
def _bowyer_watson(
    x: np.ndarray, y: np.ndarray, order: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:  # pragma: no cover - compiled
    """Triangles, neighbours and 0, or empty tables and the number of the check that failed."""
    n = x.shape[0]
    cap = 2 * n + 16
    v = np.full((cap, 3), -1, np.int64)  # vertices; -1 is the ghost vertex
    nb = np.full((cap, 3), -1, np.int64)  # neighbour opposite each vertex
    alive = np.zeros(cap, np.bool_)
    free = np.empty(cap, np.int64)
    nfree = 0
    used = 0
    empty = (np.empty((0, 3), np.int64), np.empty((0, 3), np.int64))
    # the first triangle: the first two points and the first point off their line
    i0, i1 = order[0], order[1]
    if x[i0] == x[i1] and y[i0] == y[i1]:
        return empty[0], empty[1], 1
    k2 = -1
    for q in range(2, n):
        det, ok = _orient(x[i0], y[i0], x[i1], y[i1], x[order[q]], y[order[q]])
        if ok and det != 0:
            k2 = q
            break
    if k2 < 0:
        return empty[0], empty[1], 2
    i2 = order[k2]
    det, _ = _orient(x[i0], y[i0], x[i1], y[i1], x[i2], y[i2])
    if det < 0:
        i1, i2 = i2, i1
    # triangle 0 and its three ghosts (1: edge i1-i0, 2: i2-i1, 3: i0-i2)
    v[0, 0], v[0, 1], v[0, 2] = i0, i1, i2
    v[1, 0], v[1, 1], v[1, 2] = i1, i0, -1
    v[2, 0], v[2, 1], v[2, 2] = i2, i1, -1
    v[3, 0], v[3, 1], v[3, 2] = i0, i2, -1
    nb[0, 0], nb[0, 1], nb[0, 2] = 2, 3, 1
    nb[1, 0], nb[1, 1], nb[1, 2] = 3, 2, 0  # opposite i1: edge (i0, G) -> ghost 3; opposite i0: (G, i1) -> ghost 2
    nb[2, 0], nb[2, 1], nb[2, 2] = 1, 3, 0
    nb[3, 0], nb[3, 1], nb[3, 2] = 2, 1, 0
    alive[:4] = True
    used = 4
    cavity = np.empty(cap, np.int64)
    incav = np.zeros(cap, np.bool_)
    # boundary edges of the cavity: start vertex, end vertex, outer triangle, its slot
    be0 = np.empty(cap, np.int64)
    be1 = np.empty(cap, np.int64)
    bout = np.empty(cap, np.int64)
    start_of = np.full(n + 1, -1, np.int64)  # new triangle by its first edge vertex (ghost at n)
    end_of = np.full(n + 1, -1, np.int64)
    newt = np.empty(cap, np.int64)
    last = 0
    for q in range(2, n):
        if q == k2:
            continue
        p = order[q]
        px, py = x[p], y[p]
        # walk from the last triangle toward p until a triangle holds it (or a ghost sees it)
        t = last
        steps = 0
        while True:
            steps += 1
            if steps > 4 * used + 16:
                return empty[0], empty[1], 3
            a, b, c = v[t, 0], v[t, 1], v[t, 2]
            if a < 0 or b < 0 or c < 0:
                break
            moved = False
            for k in range(3):
                u, w = v[t, (k + 1) % 3], v[t, (k + 2) % 3]
                det, _ = _orient(x[u], y[u], x[w], y[w], px, py)
                if det < 0:
                    t = nb[t, k]
                    moved = True
                    break
            if not moved:
                for k in range(3):
                    if x[v[t, k]] == px and y[v[t, k]] == py:
                        return empty[0], empty[1], 4  # a duplicated point: qhull's rules decide
                break
        hit, ok = _conflict(v, t, x, y, px, py)
        if not (hit and ok):
            return empty[0], empty[1], 5
        # the cavity: every triangle joined to t whose circumcircle holds p
        nc = 1
        cavity[0] = t
        incav[t] = True
        head = 0
        nbe = 0
        while head < nc:
            s = cavity[head]
            head += 1
            for k in range(3):
                o = nb[s, k]
                if incav[o]:
                    continue
                hit, ok = _conflict(v, o, x, y, px, py)
                if not ok:
                    for r in range(nc):
                        incav[cavity[r]] = False
                    return empty[0], empty[1], 6
                if hit:
                    cavity[nc] = o
                    incav[o] = True
                    nc += 1
        # its boundary (after the search: a triangle may join the cavity after its edge was seen)
        for r in range(nc):
            s = cavity[r]
            for k in range(3):
                o = nb[s, k]
                if not incav[o]:
                    be0[nbe] = v[s, (k + 1) % 3]
                    be1[nbe] = v[s, (k + 2) % 3]
                    bout[nbe] = o
                    nbe += 1
        for r in range(nc):
            incav[cavity[r]] = False
            alive[cavity[r]] = False
            free[nfree] = cavity[r]
            nfree += 1
        # a fan of new triangles (e0, e1, p) on the boundary edges
        for e in range(nbe):
            if nfree > 0:
                nfree -= 1
                slot = free[nfree]
            else:
                if used >= cap:
                    return empty[0], empty[1], 7
                slot = used
                used += 1
            e0, e1 = be0[e], be1[e]
            v[slot, 0], v[slot, 1], v[slot, 2] = e0, e1, p
            alive[slot] = True
            o = bout[e]
            nb[slot, 2] = o
            for k in range(3):  # the outer triangle now faces the new one across (e1, e0)
                if v[o, (k + 1) % 3] == e1 and v[o, (k + 2) % 3] == e0:
                    nb[o, k] = slot
            newt[e] = slot
            g0 = n if e0 < 0 else e0
            g1 = n if e1 < 0 else e1
            if start_of[g0] >= 0 or end_of[g1] >= 0:
                return empty[0], empty[1], 8  # the cavity boundary is not one cycle: inconsistent predicates
            start_of[g0] = slot
            end_of[g1] = slot
        for e in range(nbe):
            slot = newt[e]
            g0 = n if be0[e] < 0 else be0[e]
            g1 = n if be1[e] < 0 else be1[e]
            a1, a0 = start_of[g1], end_of[g0]
            if a1 < 0 or a0 < 0:
                return empty[0], empty[1], 9
            nb[slot, 0] = a1  # opposite e0: the edge (e1, p), shared with the triangle that starts at e1
            nb[slot, 1] = a0  # opposite e1: the edge (p, e0), shared with the triangle that ends at e0
        for e in range(nbe):
            g0 = n if be0[e] < 0 else be0[e]
            g1 = n if be1[e] < 0 else be1[e]
            start_of[g0] = -1
            end_of[g1] = -1
            if be0[e] >= 0 and be1[e] >= 0:
                last = newt[e]
    # the real triangles, numbered in slot order; a ghost neighbour is -1 (the hull)
    ids = np.full(used, -1, np.int64)
    m = 0
    h = 0
    for t in range(used):
        if alive[t]:
            if v[t, 0] >= 0 and v[t, 1] >= 0 and v[t, 2] >= 0:
                ids[t] = m
                m += 1
            else:
                h += 1
    if m != 2 * n - 2 - h:
        return empty[0], empty[1], 10
    simp = np.empty((m, 3), np.int64)
    neigh = np.empty((m, 3), np.int64)
    for t in range(used):
        if ids[t] >= 0:
            for k in range(3):
                simp[ids[t], k] = v[t, k]
                o = nb[t, k]
                neigh[ids[t], k] = ids[o] if ids[o] >= 0 else -1
    return simp, neigh, 0


@numba.njit(cache=True, nogil=True)
def _snake_order(x: np.ndarray, y: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Points in a boustrophedon order of grid cells along the longer axis (about 4 points a cell;
    a counting sort, index order within a cell)."""
    n = x.shape[0]
    x0, x1, y0, y1 = x[0], x[0], y[0], y[0]
    for i in range(n):
        x0, x1 = min(x0, x[i]), max(x1, x[i])
        y0, y1 = min(y0, y[i]), max(y1, y[i])
    wx, wy = max(x1 - x0, 1e-300), max(y1 - y0, 1e-300)
    u, v, u0, v0, wu, wv = (x, y, x0, y0, wx, wy) if wx >= wy else (y, x, y0, x0, wy, wx)
    cell = np.sqrt(wu * wv * 4.0 / n)
    if not cell > 0:
        cell = wu
    nu = min(int(wu / cell) + 1, n + 1)
    nv = min(int(wv / cell) + 1, n + 1)
    key = np.empty(n, np.int64)
    count = np.zeros(nu * nv + 1, np.int64)
    for i in range(n):
        cu = min(int((u[i] - u0) / cell), nu - 1)
        cv = min(int((v[i] - v0) / cell), nv - 1)
        if cu % 2 == 1:
            cv = nv - 1 - cv
        key[i] = cu * nv + cv
        count[key[i] + 1] += 1
    for c in range(nu * nv):
        count[c + 1] += count[c]
    order = np.empty(n, np.int64)
    for i in range(n):
        order[count[key[i]]] = i
        count[key[i]] += 1
    return order


def delaunay(st: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Delaunay triangles of 2-D points and their neighbours, or None when qhull must decide.

    Parameters
    ----------
    st : (n, 2) ndarray of float
        The points (any length unit).

    Returns
    -------
    (simplices, neighbors) or None
        As ``scipy.spatial.Delaunay``'s: (T, 3) int vertex indices of every triangle,
        counter-clockwise, and (T, 3) int the triangle opposite each vertex (-1 on the hull).
        None for duplicated points, a test too close to call, fewer than 3 points or all
        on a line.

    Examples
    --------
    A unit square with a point inside: four triangles, each with one edge on the hull.

    >>> tri, nb = delaunay(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.4]]))
    >>> len(tri), int((nb < 0).sum())
    (4, 4)
    """
    p = np.asarray(st, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 or not np.isfinite(p).all():
        return None
    x, y = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])
    simp, neigh, status = _bowyer_watson(x, y, _snake_order(x, y))
    return (simp, neigh) if status == 0 else None
