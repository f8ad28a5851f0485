"""Which root (plant) every point of a cluster of several plants belongs to, along ways that keep their heading.

A plant reaches the points of its own leaf from its stem along that leaf, running straight on
over the leaf's surface; a neighbour reaches the same points only by running along its own leaf
to where the two touch and turning there onto the other. Beyond such a contact both ways pass
through it, so the plain geodesic leaves the far piece of the leaf to a tie that the few
millimetres between the two ways at the contact decide (``docs/method.md``, Skeleton).
:func:`turn_share` stretches every step by how far the way has turned: a step of length ``c``
(its graph cost) costs ``c (1 + weight (1 - cos phi))``, ``phi`` the angle between the way's
heading over the stretch of length ``scale`` that ends ``scale`` behind the step (anchor ``b``
to anchor ``a``) and the chord from ``a`` to the step's end. Near a source the way is shorter
than ``2 scale`` and has no heading: no stretch.

The search is Dijkstra's from all sources at once, each point settled by the cheapest way that
reaches it (a label-setting approximation: the cost of a step depends on the way behind it,
through the points' parents), compiled by numba. A settled point bars every later way: where the
neighbour's way reaches a contact first and crosses the whole width of the leaf there without
turning, the leaf's own way cannot pass and its far piece still goes to the neighbour. Searching
each root's ways apart (no such bar) measured worse on ``tune`` (``docs/method.md``, Skeleton).
"""

from __future__ import annotations

import numba
import numpy as np
from scipy import sparse

__all__ = ["turn_share"]


def turn_share(
    graph: sparse.csr_matrix,
    pts: np.ndarray,
    sources: np.ndarray,
    group: np.ndarray,
    *,
    scale: float,
    weight: float,
) -> np.ndarray:
    """Root (``group`` of the source) of every point along the turn-stretched graph; -1 where unreachable.

    Parameters
    ----------
    graph : (N, N) sparse.csr_matrix
        Symmetric neighbourhood graph of ``pts``, step costs (lengths, or stretched lengths).
    pts : (N, 3) ndarray of float
        The graph's points, unit of ``scale``.
    sources, group : (S,) ndarray of int
        Source points and the root ordinal of each (several points may form one root).
    scale : float
        Length of the stretch of way whose direction is its heading, unit of ``pts``.
    weight : float
        Turn stretch; 0 is the plain nearest source along ``graph``.

    Returns
    -------
    (N,) ndarray of int64

    Examples
    --------
    An L of points 1 cm apart: root 0 at the end of the 0.6 m arm along x, root 1 at the top of
    the 0.4 m arm standing at its corner. The plain share meets half-way, 10 cm short of the
    corner on the long arm; there the way from root 1 has just turned the corner and the turn
    stretch moves the meeting point towards it (points 45-59 are the long arm's last 15 cm):

    >>> from laiflow.geometry._core.graph import neighbourhood_graph
    >>> arm = np.c_[np.arange(0, 0.6, 0.01), np.zeros(60), np.zeros(60)]
    >>> upright = np.c_[np.full(40, 0.6), np.arange(0.0, 0.4, 0.01), np.zeros(40)]
    >>> p = np.vstack([arm, upright])
    >>> g = neighbourhood_graph(p, radius=0.015, k=2)
    >>> src, grp = np.array([0, 99]), np.array([0, 1])
    >>> turn_share(g, p, src, grp, scale=0.05, weight=0.0)[45:60].tolist()
    [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    >>> turn_share(g, p, src, grp, scale=0.05, weight=10.0)[45:60].tolist()
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1]
    """
    n = graph.shape[0]
    src = np.asarray(sources, dtype=np.int64).reshape(-1)
    grp = np.asarray(group, dtype=np.int64).reshape(-1)
    if n == 0 or not len(src):
        return np.full(n, -1, dtype=np.int64)
    return _search(
        graph.indptr.astype(np.int64),
        graph.indices.astype(np.int64),
        graph.data.astype(np.float64),
        np.ascontiguousarray(pts, dtype=np.float64),
        src,
        grp,
        float(scale),
        float(weight),
    )


@numba.njit(cache=True, nogil=True)
def _push(hk: np.ndarray, hv: np.ndarray, size: int, key: float, val: int) -> int:  # pragma: no cover - compiled
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        up = (i - 1) // 2
        if hk[up] <= hk[i]:
            break
        hk[up], hk[i] = hk[i], hk[up]
        hv[up], hv[i] = hv[i], hv[up]
        i = up
    return size + 1


@numba.njit(cache=True, nogil=True)
def _pop(hk: np.ndarray, hv: np.ndarray, size: int) -> int:  # pragma: no cover - compiled
    size -= 1
    hk[0] = hk[size]
    hv[0] = hv[size]
    i = 0
    while True:
        a, b, m = 2 * i + 1, 2 * i + 2, i
        if a < size and hk[a] < hk[m]:
            m = a
        if b < size and hk[b] < hk[m]:
            m = b
        if m == i:
            break
        hk[m], hk[i] = hk[i], hk[m]
        hv[m], hv[i] = hv[i], hv[m]
        i = m
    return size


@numba.njit(cache=True, nogil=True)
def _back(parent: np.ndarray, length: np.ndarray, p: int, reach: float) -> int:  # pragma: no cover - compiled
    """The ancestor of ``p`` at least ``reach`` of way behind it (-1 when the way is shorter)."""
    a = p
    while length[p] - length[a] < reach:
        if parent[a] < 0:
            return -1
        a = parent[a]
    return a


@numba.njit(cache=True, nogil=True)
def _unit(pts: np.ndarray, i: int, j: int) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Unit vector from point ``i`` to point ``j`` (zero where they coincide)."""
    x, y, z = pts[j, 0] - pts[i, 0], pts[j, 1] - pts[i, 1], pts[j, 2] - pts[i, 2]
    n = np.sqrt(x * x + y * y + z * z)
    return (x / n, y / n, z / n) if n > 0 else (0.0, 0.0, 0.0)


@numba.njit(cache=True, nogil=True)
def _search(indptr, indices, data, pts, src, grp, scale, weight):  # pragma: no cover - compiled
    n = len(indptr) - 1
    cost = np.full(n, np.inf)
    length = np.zeros(n)
    parent = np.full(n, -1, dtype=np.int64)
    root = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    hk = np.empty(len(indices) + len(src) + 1)
    hv = np.empty(len(indices) + len(src) + 1, dtype=np.int64)
    size = 0
    for i in range(len(src)):
        s = src[i]
        if root[s] < 0:  # a point of two roots' patches is the first's
            cost[s] = 0.0
            root[s] = grp[i]
            size = _push(hk, hv, size, 0.0, s)
    while size > 0:
        key = hk[0]
        p = hv[0]
        size = _pop(hk, hv, size)
        if done[p] or key > cost[p]:
            continue
        done[p] = True
        # the heading: from anchor b to anchor a, a stretch of ``scale`` that ends ``scale`` behind p
        a = _back(parent, length, p, scale) if weight > 0 else -1
        b = _back(parent, length, a, scale) if a >= 0 else -1
        hx, hy, hz = _unit(pts, b, a) if b >= 0 else (0.0, 0.0, 0.0)
        for j in range(indptr[p], indptr[p + 1]):
            q = indices[j]
            if done[q]:
                continue
            c = data[j]
            if b >= 0:
                cx, cy, cz = _unit(pts, a, q)
                c = c * (1.0 + weight * (1.0 - (hx * cx + hy * cy + hz * cz)))
            nc = cost[p] + c
            if nc < cost[q]:
                cost[q] = nc
                length[q] = length[p] + np.sqrt(
                    (pts[q, 0] - pts[p, 0]) ** 2 + (pts[q, 1] - pts[p, 1]) ** 2 + (pts[q, 2] - pts[p, 2]) ** 2
                )
                parent[q] = p
                root[q] = root[p]
                size = _push(hk, hv, size, nc, q)
    return root
