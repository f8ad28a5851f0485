"""The working set of a leaf and the slab test: which points a leaf is measured on.

* :func:`working_set`: the points a dense leaf is measured on (an area does
  not need 20 000 points: a uniform random thinning to a budget keeps every
  density ratio the estimators rely on, at a fraction of the cost);
* :func:`slab_inliers`: which points lie on the blade's slab (not floaters,
  not isolated), and :func:`surface_spacing`, the in-surface point spacing
  (duplicated points count once); :func:`spacing_and_slab`, both from one
  nearest-neighbour table.
"""

from __future__ import annotations

import logging
from functools import lru_cache

import numba
import numpy as np
from scipy.spatial import cKDTree

from laiflow.errors import UsageError
from laiflow.geometry._core.knn2d import knn_self_2d
from laiflow.geometry._core.thinning import workers_for

__all__ = [
    "LEAF_POINTS",
    "SLAB_NEIGHBOURS",
    "even_subset",
    "slab_inliers",
    "spacing_and_slab",
    "spacing_slab_table",
    "surface_spacing",
    "working_set",
]

logger = logging.getLogger(__name__)

#: Distinct point locations a leaf is measured on (denser leaves are thinned to about this many;
#: the budget's measured cost and accuracy are in docs/method.md, Leaf area, Working set).
LEAF_POINTS = 3200

_M1, _M2, _M3 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9)


def _unit_hash(points: np.ndarray, salt: int) -> np.ndarray:
    """A uniform number in [0, 1) per point, a function of its place in the leaf (and ``salt``) only.

    The points are first put in the leaf's own frame (:func:`_canonical`:
    centroid and principal axes), so a rotated, moved or scaled copy of the
    leaf draws the same numbers; then hashed on a grid there (:func:`grid_hash`).
    """
    return grid_hash(_canonical(points), salt)


def _canonical(points: np.ndarray) -> np.ndarray:
    """Coordinates in the point set's own frame: from its centroid along its principal axes.

    Each axis points where the third moment along it is positive, so the frame
    (and any function of these coordinates) does not depend on the pose of the
    input: a rotated or moved copy gives the same coordinates up to float
    rounding, far below the hash grid of :func:`grid_hash`. (Axes with equal
    variances, or a third moment of zero, are not fixed by this; the hash is
    then as uniform as before, only not pose-free.)
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if len(pts) < 2:
        return pts - pts.mean(axis=0) if len(pts) else pts
    c = _column_means(pts)  # pts.mean(axis=0), summed row after row as numpy does
    d = pts - c
    _, axes = np.linalg.eigh(d.T @ d)
    q = _rotate(pts, c, np.ascontiguousarray(axes))  # row by row: equal rows stay equal, bit for bit
    m3, scale = _third_moments(q)
    # the sign of each third moment; einsum's own sum only where this one is within rounding of 0
    # (einsum adds in another order; far from 0 both have the same sign)
    unsure = np.abs(m3) <= 1e-9 * scale
    flip = np.where(unsure, np.einsum("ij,ij,ij->j", q, q, q) < 0.0, m3 < 0.0) if unsure.any() else m3 < 0.0
    q[:, flip] *= -1.0
    return q


@numba.njit(cache=True, nogil=True)
def _column_means(pts: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``pts.mean(axis=0)`` of an (n, 3) C-ordered array: numpy reduces axis 0 row after row, so the same sums."""
    out = np.zeros(3)
    for i in range(pts.shape[0]):
        for d in range(3):
            out[d] += pts[i, d]
    return out / pts.shape[0]


@numba.njit(cache=True, nogil=True)
def _third_moments(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Sum of ``q**3`` per column and of ``|q|**3`` (its rounding scale), row after row."""
    m3 = np.zeros(3)
    sc = np.zeros(3)
    for i in range(q.shape[0]):
        for d in range(3):
            v = q[i, d] * q[i, d] * q[i, d]
            m3[d] += v
            sc[d] += abs(v)
    return m3, sc


@numba.njit(cache=True, nogil=True)
def _rotate(pts: np.ndarray, c: np.ndarray, axes: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``(pts - c) @ axes``, each row summed in the same order."""
    n = pts.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        d0, d1, d2 = pts[i, 0] - c[0], pts[i, 1] - c[1], pts[i, 2] - c[2]
        for j in range(3):
            out[i, j] = d0 * axes[0, j] + d1 * axes[1, j] + d2 * axes[2, j]
    return out


def grid_hash(points: np.ndarray, salt: int) -> np.ndarray:
    """SplitMix64 finaliser of each point's cell on a grid of 2**-24 of the extent, as a number in [0, 1).

    Duplicated points get the same number, so a thinning by it keeps or drops
    every copy of a location together and does not depend on the order of
    the rows; a scaled or translated copy hashes alike (float rounding is far
    below the grid step).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if len(pts) == 0:
        return np.empty(0)
    lo, hi = _bounds(pts)
    ext = max(float(np.max(hi - lo)), 1e-300)
    # (2**24 + 1/2) cells over the extent: the farthest point lands mid-cell, not on a cell edge where
    # float rounding of the extent would move it by one
    return _splitmix(pts, lo, (2.0**24 + 0.5) / ext, np.uint64(salt))


@numba.njit(cache=True, nogil=True)
def _bounds(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """``pts.min(axis=0), pts.max(axis=0)`` in one pass."""
    lo = pts[0].copy()
    hi = pts[0].copy()
    for i in range(1, pts.shape[0]):
        for d in range(3):
            v = pts[i, d]
            if v < lo[d]:
                lo[d] = v
            if v > hi[d]:
                hi[d] = v
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _splitmix(
    pts: np.ndarray, lo: np.ndarray, scale: float, salt: np.uint64
) -> np.ndarray:  # pragma: no cover - compiled
    """The SplitMix64 finaliser of each point's grid coordinates ``floor((p - lo) scale)``, as a number in [0, 1)."""
    n = pts.shape[0]
    out = np.empty(n)
    for i in range(n):
        b0 = np.uint64(np.int64(np.floor((pts[i, 0] - lo[0]) * scale)))
        b1 = np.uint64(np.int64(np.floor((pts[i, 1] - lo[1]) * scale)))
        b2 = np.uint64(np.int64(np.floor((pts[i, 2] - lo[2]) * scale)))
        x = (b0 * _M1) ^ (b1 * _M2) ^ (b2 * _M3) ^ salt
        x ^= x >> np.uint64(30)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x *= np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
        out[i] = np.float64(x >> np.uint64(11)) * 2.0**-53
    return out


def working_set(
    points: np.ndarray, *, max_points: int | None = LEAF_POINTS, rng: np.random.Generator | int | None = 0
) -> np.ndarray:
    """The points a leaf is measured on: all of them, or a uniform random thinning to a budget.

    Every distinct location is kept independently with the same probability
    ``p``, set so that about ``max_points`` distinct locations stay (points
    beyond them only refine a surface that is already resolved: the lattice
    has ~150 nodes, the outline a few hundred boundary points). A
    Bernoulli thinning is a lower-density sample of the same distribution,
    so the density ratios the estimators rely on (plateau against margin in
    :func:`margin_blur`, the half cells of the outline, the slab test) hold
    as they did; only the spacing grows, by ``sqrt(1 / p)``. The choice is
    by a hash of each point's coordinates in the leaf's own frame, salted
    from ``rng``: copies of a location stay together, and the set depends
    neither on the row order nor on the pose, position or scale of the leaf.

    Parameters
    ----------
    points : (N, 3) ndarray of float
    max_points : int or None
        Budget of distinct locations; None keeps every point.
    rng : numpy.random.Generator or int or None
        Draws the salt.

    Returns
    -------
    (M,) ndarray of int
        Increasing row indices (``arange(N)`` when ``N <= max_points``).

    Examples
    --------
    10 000 points thinned to about 3200; every copy of a point goes with it:

    >>> pts = np.random.default_rng(0).random((10000, 3))
    >>> len(working_set(pts, max_points=3200, rng=0)), len(working_set(np.vstack([pts, pts]), max_points=3200, rng=0))
    (3148, 6296)
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    salt = int(np.random.default_rng(rng).integers(0, 2**63))
    if max_points is None or n <= max_points:
        return np.arange(n)
    if max_points < 1:
        raise UsageError(f"max_points must be at least 1, got {max_points}")
    u = _unit_hash(pts, salt)
    p = max_points / n
    keep = u < p
    # duplicated locations: keep enough *distinct* ones (copies share their number)
    distinct = np.unique(u[keep]).size
    if 0 < distinct < keep.sum():
        p = min(1.0, p * keep.sum() / distinct)
        keep = u < p
    return np.flatnonzero(keep)


def even_subset(points: np.ndarray, size: int, *, salt: int = 0) -> np.ndarray:
    """A spatially even subset of about ``size`` points: one per run of consecutive points along a Z-order curve.

    The points, in the leaf's own principal-axis frame (:func:`_canonical`, so the pick depends
    on neither their pose nor their row order), are ordered along a Z-order (Morton) curve and
    cut into ``size`` runs of equal count; a run is a compact patch of the leaf, and from each the
    point of least hash (:func:`grid_hash`, salted) is kept: a stratified sample, even where a
    uniform random one leaves clumps and gaps.

    Parameters
    ----------
    points : (N, 3) ndarray of float
    size : int
        Points to keep (all of them when ``size >= N``).
    salt : int
        Salts the hash that picks within a run.

    Returns
    -------
    (M,) ndarray of int
        Increasing row indices, ``M = min(size, N)``.

    Examples
    --------
    >>> pts = np.random.default_rng(0).random((10000, 3))
    >>> len(even_subset(pts, 1000)), len(even_subset(pts, 20000))
    (1000, 10000)
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if size < 1:
        raise UsageError(f"an even subset needs a size of at least 1, got {size}")
    if size >= n:
        return np.arange(n)
    q = _canonical(pts)
    order = np.argsort(_morton(q), kind="stable")
    return np.sort(_least_per_run(order, grid_hash(q, salt), int(size)))


@numba.njit(cache=True, nogil=True)
def _morton(q: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Z-order code of every row of ``q`` on a cube of 2**21 cells a side over its bounding box."""
    n = q.shape[0]
    lo = q[0].copy()
    hi = q[0].copy()
    for i in range(1, n):
        for d in range(3):
            lo[d] = min(lo[d], q[i, d])
            hi[d] = max(hi[d], q[i, d])
    ext = max(max(hi[0] - lo[0], hi[1] - lo[1]), max(hi[2] - lo[2], 1e-300))
    scale = (2.0**21 - 1.0) / ext
    out = np.empty(n, np.uint64)
    for i in range(n):
        code = np.uint64(0)
        for d in range(3):
            v = np.uint64(np.int64(min((q[i, d] - lo[d]) * scale, 2.0**21 - 1.0)))
            # spread the 21 bits of v to every third bit
            v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
            v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
            v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
            v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
            v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
            code |= v << np.uint64(d)
        out[i] = code
    return out


@numba.njit(cache=True, nogil=True)
def _least_per_run(order: np.ndarray, u: np.ndarray, size: int) -> np.ndarray:  # pragma: no cover - compiled
    """The row of least ``u`` in each of ``size`` runs of ``order`` of equal count."""
    n = order.shape[0]
    out = np.empty(size, np.int64)
    for r in range(size):
        a, b = (r * n) // size, ((r + 1) * n) // size
        best = order[a]
        for j in range(a + 1, b):
            if u[order[j]] < u[best]:
                best = order[j]
        out[r] = best
    return out


#: Neighbours (in ``(s, t)``) whose median height is the local surface of a point.
SLAB_NEIGHBOURS = 12


def slab_inliers(s: np.ndarray, t: np.ndarray, h: np.ndarray, *, spacing: float, sigma_h: float) -> np.ndarray:
    """Points on the leaf's slab and not isolated in ``(s, t)``.

    The slab is local: a point is on it when its height ``h`` is within 3.5
    robust sigma (at least 2 spacings) of the median height of its
    :data:`SLAB_NEIGHBOURS` nearest neighbours in ``(s, t)``. Real surface
    detail that the smooth frame does not follow (wavy margins, a curl at
    the tip) is shared by the neighbours and kept; floaters and mismatches
    that land near the blade are not. A slab point is isolated when its
    nearest slab neighbour is farther than 3 spacings or its second than 6.

    Parameters
    ----------
    s, t, h : (n,) ndarray of float, metres
    spacing : float
        In-surface point spacing, metres.
    sigma_h : float
        Robust sigma of ``h`` (used when there are too few points for neighbours).

    Returns
    -------
    (n,) ndarray of bool
    """
    n = len(s)
    if n <= SLAB_NEIGHBOURS or spacing <= 0:
        return _within(h, sigma_h, spacing)
    st = np.column_stack([s, t])
    _, nb = _self_knn(st, SLAB_NEIGHBOURS + 1)
    near = _on_local_slab(h, nb, spacing)
    inlier = near.copy()
    if near.sum() > 4:
        sn = st[near]
        d = cKDTree(sn).query(sn, k=3, workers=workers_for(len(sn)))[0]
        if not d[:, 1].all():  # duplicated points: the neighbours are distinct locations
            loc, inv = np.unique(sn, axis=0, return_inverse=True)
            d = np.full((len(loc), 3), np.inf)
            if len(loc) > 2:
                d = cKDTree(loc).query(loc, k=3, workers=workers_for(len(loc)))[0]
            d = d[inv.ravel()]
        inlier[near] = _not_isolated(d[:, 1], d[:, 2], spacing)
    return inlier


def _within(r: np.ndarray, sigma: float, spacing: float) -> np.ndarray:
    """The slab rule: ``|r|`` within 3.5 robust sigma, and at least 2 spacings."""
    return np.abs(r) <= max(3.5 * sigma, 2.0 * spacing)


def _on_local_slab(h: np.ndarray, nb: np.ndarray, spacing: float) -> np.ndarray:
    """:func:`_within` for the heights ``h`` off the median of the neighbours ``nb[:, 1:]`` (a kNN table)."""
    r = h - neighbour_median(np.ascontiguousarray(h, dtype=np.float64), np.ascontiguousarray(nb, dtype=np.int64))
    return _within(r, 1.4826 * float(np.median(np.abs(r))), spacing)


def _not_isolated(d1: np.ndarray, d2: np.ndarray, spacing: float) -> np.ndarray:
    """A slab point's nearest slab neighbour (``d1``) within 3 spacings and its second (``d2``) within 6."""
    return (d1 <= 3.0 * spacing) & (d2 <= 6.0 * spacing)


def _self_knn(st: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``cKDTree(st).query(st, k=k)`` of a leaf's ``(s, t)``: on a grid (:func:`knn_self_2d`, the same
    distances) unless the coordinates are not all finite."""
    if np.isfinite(st).all():
        return knn_self_2d(st, k)
    return cKDTree(st).query(st, k=k, workers=workers_for(len(st)))


def first_in(dist: np.ndarray, idx: np.ndarray, member: np.ndarray, need: int) -> np.ndarray:
    """Distances to the ``need`` nearest neighbours (columns 1.. of a kNN table) that are ``member``s; inf if fewer.

    The table's rows are ascending, so these are the first ``need`` member columns of each row.
    """
    return _first_members(
        np.ascontiguousarray(dist), np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(member), int(need)
    )


@numba.njit(cache=True, nogil=True)
def _first_members(
    dist: np.ndarray, idx: np.ndarray, member: np.ndarray, need: int
) -> np.ndarray:  # pragma: no cover - compiled
    out = np.full((dist.shape[0], need), np.inf)
    for i in range(dist.shape[0]):
        q = 0
        for j in range(1, dist.shape[1]):
            if q == need:
                break
            if member[idx[i, j]]:
                out[i, q] = dist[i, j]
                q += 1
    return out


def neighbour_median(h: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``np.median(h[idx[:, 1:]], axis=1)`` (the middle value, or the mean of the two middle ones).

    Each row's values are put in order by a sorting network pruned to the middle
    (:func:`median_network`): compare-exchanges without branches, a third of the time of an
    insertion sort, whose branches the random values mispredict.
    """
    k = idx.shape[1] - 1
    if k < 1:
        return np.full(idx.shape[0], np.nan)
    return _network_medians(
        np.ascontiguousarray(h, dtype=np.float64), np.ascontiguousarray(idx, dtype=np.int64), median_network(k)
    )


@lru_cache(maxsize=32)
def median_network(k: int) -> np.ndarray:
    """Compare-exchanges ``(i, j)``, (C, 2) int64, that bring the middle of ``k`` values (the middle one,
    or the two middle ones) to their sorted places ``k // 2`` (and ``k // 2 - 1``).

    Batcher's odd-even merge sort on the next power of two, its wires past ``k`` taken as
    ``+inf`` (a compare-exchange with one of them changes nothing, so it is left out), and every
    compare-exchange that cannot reach a middle place left out.
    """
    width = 1
    while width < k:
        width *= 2
    pairs = []
    p = 1
    while p < width:
        q = p
        while q >= 1:
            for j in range(q % p, width - q, 2 * q):
                for i in range(min(q, width - j - q)):
                    if (i + j) // (2 * p) == (i + j + q) // (2 * p):
                        pairs.append((i + j, i + j + q))
            q //= 2
        p *= 2
    need = {k // 2} if k % 2 else {k // 2 - 1, k // 2}
    keep = []
    for i, j in reversed(pairs):
        if j < k and (i in need or j in need):
            keep.append((i, j))
            need |= {i, j}
    out = np.array(keep[::-1], dtype=np.int64).reshape(-1, 2)
    out.flags.writeable = False
    return out


@numba.njit(cache=True, nogil=True)
def sorted_middle(buf: np.ndarray, k: int, net: np.ndarray) -> float:  # pragma: no cover - compiled
    """The median of ``buf[:k]`` (``buf`` reordered) by the compare-exchanges ``net`` (:func:`median_network`)."""
    for c in range(net.shape[0]):
        i, j = net[c, 0], net[c, 1]
        a, b = buf[i], buf[j]
        buf[i] = min(a, b)
        buf[j] = max(a, b)
    if k % 2 == 1:
        return buf[k // 2]
    return (buf[k // 2 - 1] + buf[k // 2]) / 2.0


@numba.njit(cache=True, nogil=True)
def _network_medians(h: np.ndarray, idx: np.ndarray, net: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    n, k = idx.shape[0], idx.shape[1] - 1
    out = np.empty(n)
    buf = np.empty(k)
    for i in range(n):
        for j in range(k):
            buf[j] = h[idx[i, j + 1]]
        out[i] = sorted_middle(buf, k, net)
    return out


def spacing_and_slab(
    s: np.ndarray, t: np.ndarray, h: np.ndarray, near: np.ndarray, *, sigma_h: float
) -> tuple[float, np.ndarray]:
    """:func:`surface_spacing` of the ``near`` points and :func:`slab_inliers` with it, from one kNN query.

    See :func:`spacing_slab_table`, which also returns the table.
    """
    sp, inlier, _ = spacing_slab_table(s, t, h, near, sigma_h=sigma_h)
    return sp, inlier


def spacing_slab_table(
    s: np.ndarray, t: np.ndarray, h: np.ndarray, near: np.ndarray, *, sigma_h: float
) -> tuple[float, np.ndarray, np.ndarray | None]:
    """:func:`surface_spacing` of the ``near`` points and :func:`slab_inliers` with it, from one kNN query.

    The same numbers as the two functions (which this falls back to when
    points are duplicated), with every nearest-neighbour distance read off
    one :data:`SLAB_NEIGHBOURS`-NN table of all points in ``(s, t)``; the few
    points with no qualifying neighbour among theirs are queried exactly.

    Parameters
    ----------
    s, t, h : (n,) ndarray of float, metres
    near : (n,) ndarray of bool
        Points whose spacing is measured (close to the surface).
    sigma_h : float
        Robust sigma of ``h``.

    Returns
    -------
    spacing : float
    inlier : (n,) ndarray of bool
    table : (n, SLAB_NEIGHBOURS + 1) ndarray of int64 or None
        The kNN table's indices (row ``i``: ``i`` itself, then its neighbours by distance), which
        :func:`~laiflow.geometry.leaf.blur.normal_noise` can reuse; None when points are
        duplicated or too few for it (the fallbacks above).
    """
    n = len(s)
    st = np.column_stack([s, t])
    if n <= SLAB_NEIGHBOURS + 1:
        sp = surface_spacing(st[near])
        return sp, slab_inliers(s, t, h, spacing=sp, sigma_h=sigma_h), None
    dist, idx = _self_knn(st, SLAB_NEIGHBOURS + 1)
    if not dist[:, 1].all():  # duplicated points: the distinct-location rules of the two functions
        sp = surface_spacing(st[near])
        return sp, slab_inliers(s, t, h, spacing=sp, sigma_h=sigma_h), None
    d1 = first_in(dist[near], idx[near], near, 1)[:, 0]
    miss = ~np.isfinite(d1)
    if miss.any():
        sn = st[near]
        d1[miss] = cKDTree(sn).query(sn[miss], k=2, workers=1)[0][:, 1]
    sp = float(np.median(d1)) if d1.size >= 2 else 0.0
    if sp <= 0:
        return sp, slab_inliers(s, t, h, spacing=sp, sigma_h=sigma_h), None
    slab = _on_local_slab(h, idx, sp)
    inlier = slab.copy()
    if slab.sum() > 4:
        d = first_in(dist[slab], idx[slab], slab, 2)
        miss = ~np.isfinite(d[:, 1])
        if miss.any():
            ss = st[slab]
            d[miss] = cKDTree(ss).query(ss[miss], k=3, workers=1)[0][:, 1:]
        inlier[slab] = _not_isolated(d[:, 0], d[:, 1], sp)
    return sp, inlier, idx


def surface_spacing(st: np.ndarray) -> float:
    """Median distance from a point of ``st`` ((n, 2), metres) to its nearest distinct neighbour.

    Duplicated points (merged scans, SfM output) are one location, as in
    :func:`laiflow.geometry._core.spacing.point_spacing`; 0 when there are fewer
    than two distinct points.
    """
    if len(st) < 2:
        return 0.0
    d1 = cKDTree(st).query(st, k=2, workers=workers_for(len(st)))[0][:, 1]
    if not d1.all():
        loc = np.unique(st, axis=0)
        if len(loc) < 2:
            return 0.0
        d1 = cKDTree(loc).query(loc, k=2, workers=workers_for(len(loc)))[0][:, 1]
    return float(np.median(d1))
