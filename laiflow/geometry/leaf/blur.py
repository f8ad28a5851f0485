"""How much a leaf's blur widens its outline, from the points' own spread normal to the leaf surface.

A scan that blurs a blade (depth noise along oblique rays, camera pose error that offsets each
view's copy of the surface) moves its points both normal to the surface and within it. The
outline of the points is then wider than the blade. The spread normal to the surface is easy
to measure (the height ``h`` of each point above the leaf frame's surface); the spread within
the surface, across the margin, is not. Assumed here: the blur is isotropic, so the in-surface
blur across the margin has the same standard deviation as the normal one (measured on the
``tune`` scenes: the in-surface blur implied by the band widths against the truth's is 1.07-1.10
times the normal one, docs/method.md, Leaf area, Blur deconvolution).

* :func:`normal_noise`: robust standard deviation of ``h`` about the median of each point's
  nearest neighbours in ``(s, t)``: real surface detail that the smooth frame does not follow
  (ruffled or wavy margins, a curl) is shared by the neighbours and cancels; blur does not.
* :func:`deconvolved_width`: the width of a uniformly sampled strip whose
  :func:`~laiflow.geometry.leaf.margins.band_edges` width, blurred by a Gaussian of the given
  sigma, is the measured one (the blurred strip's quantiles have a closed form).
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import norm

from laiflow.geometry.leaf.margins import edges_from_quantiles
from laiflow.geometry.leaf.working_set import median_network, sorted_middle

__all__ = ["deconvolved_width", "normal_noise", "normal_noise_in", "quantile_width_ratio"]

#: Nearest neighbours in ``(s, t)`` whose median height is the local surface in :func:`normal_noise`
#: (8, a ring of neighbours around a point on a regular sampling; not tuned).
NOISE_NEIGHBOURS = 8


def normal_noise(s: np.ndarray, t: np.ndarray, h: np.ndarray, *, k: int = NOISE_NEIGHBOURS) -> float:
    """Robust standard deviation of the points' heights about their neighbours' median height, metres.

    The neighbours' median has its own sampling noise (variance ``pi sigma**2 / (2 k)`` for a
    median of ``k`` normal values), which is taken out.

    Parameters
    ----------
    s, t, h : (n,) ndarray of float, metres
        Leaf coordinates of the (inlier) points.
    k : int
        Neighbours per point.

    Returns
    -------
    float
        0 with fewer than ``k + 1`` points.

    Examples
    --------
    A flat blade with 2 mm of normal noise, and one without noise whose surface waves by 5 mm
    (wavelength 4 cm; 3 mm point spacing):

    >>> gen = np.random.default_rng(0)
    >>> s, t = gen.random((2, 4000)) * [[0.5], [0.08]]
    >>> round(normal_noise(s, t, gen.normal(0, 0.002, 4000)), 4)
    0.002
    >>> normal_noise(s, t, 0.005 * np.sin(2 * np.pi * s / 0.04)) < 0.001
    True
    """
    st = np.column_stack([np.asarray(s, float), np.asarray(t, float)])
    hv = np.asarray(h, float)
    if len(st) <= k:
        return 0.0
    _, nb = cKDTree(st).query(st, k + 1)
    return _robust_noise(hv - np.median(hv[nb[:, 1:]], axis=1), k)


def _robust_noise(dev: np.ndarray, k: int) -> float:
    """:func:`normal_noise` from the deviations of the heights from their neighbours' median."""
    return float(1.4826 * np.median(np.abs(dev)) / np.sqrt(1.0 + np.pi / (2.0 * k)))


def normal_noise_in(
    s: np.ndarray, t: np.ndarray, h: np.ndarray, member: np.ndarray, table: np.ndarray, *, k: int = NOISE_NEIGHBOURS
) -> float:
    """``normal_noise(s[member], t[member], h[member], k=k)``, its neighbours read off a kNN table of all points.

    The ``k`` nearest members of a member are the first ``k`` members in its row of the table
    (ascending), so the answer is :func:`normal_noise`'s (up to neighbours at exactly equal
    distances); a member with fewer than ``k`` members in its row is queried exactly. Saves the
    tree that :func:`normal_noise` builds when the leaf frame's fit has the table already
    (:func:`~laiflow.geometry.leaf.working_set.spacing_slab_table`).

    Parameters
    ----------
    s, t, h : (n,) ndarray of float, metres
    member : (n,) ndarray of bool
        The points measured (the inliers).
    table : (n, m) ndarray of int
        Row ``i``: point ``i`` itself, then its ``m - 1`` nearest points in ``(s, t)``, nearest first,
        with no two points at the same place (index ``n``: none).
    k : int
        Neighbours per point.

    Returns
    -------
    float
    """
    mem = np.ascontiguousarray(member, dtype=np.bool_)
    if int(mem.sum()) <= k:
        return 0.0
    hv = np.ascontiguousarray(h, dtype=np.float64)
    med, short = _member_medians(hv, np.ascontiguousarray(table, dtype=np.int64), mem, int(k), median_network(int(k)))
    if short.any():
        st = np.column_stack([np.asarray(s, float)[mem], np.asarray(t, float)[mem]])
        hm = hv[mem]
        rows = np.flatnonzero(short)
        if len(rows) * len(st) <= _BRUTE_PAIRS:  # a few rows (at the margins): against every member
            med[short] = _nearest_medians(st, hm, rows, int(k))
        else:
            _, nb = cKDTree(st).query(st[short], k + 1)
            med[short] = np.median(hm[nb[:, 1:]], axis=1)
    return _robust_noise(hv[mem] - med, k)


#: Point pairs up to which :func:`normal_noise_in` searches its short rows by brute force, not a tree.
_BRUTE_PAIRS = 2_000_000


@numba.njit(cache=True, nogil=True)
def _nearest_medians(st: np.ndarray, h: np.ndarray, rows: np.ndarray, k: int) -> np.ndarray:  # pragma: no cover
    """Median height of the ``k`` nearest other points of each of ``rows`` (distinct points), by
    comparing all: ``np.median(h[cKDTree(st).query(st[rows], k + 1)[1][:, 1:]], axis=1)``."""
    n = st.shape[0]
    out = np.empty(rows.shape[0])
    d2 = np.empty(k)
    hv = np.empty(k)
    for r in range(rows.shape[0]):
        i = rows[r]
        m = 0
        for o in range(n):
            if o == i:
                continue
            dx, dy = st[o, 0] - st[i, 0], st[o, 1] - st[i, 1]
            dd = dx * dx + dy * dy
            if m == k and dd >= d2[k - 1]:
                continue
            p = m if m < k else k - 1
            while p > 0 and d2[p - 1] > dd:
                d2[p], hv[p] = d2[p - 1], hv[p - 1]
                p -= 1
            d2[p], hv[p] = dd, h[o]
            if m < k:
                m += 1
        vals = np.sort(hv[:m])
        out[r] = vals[m // 2] if m % 2 == 1 else (vals[m // 2 - 1] + vals[m // 2]) / 2.0
    return out


@numba.njit(cache=True, nogil=True)
def _member_medians(
    h: np.ndarray, idx: np.ndarray, member: np.ndarray, k: int, net: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Per member (in order): the median height of the first ``k`` members after column 0 of its row
    (as ``np.median``, by the sorting network ``net``), and whether its row held fewer than ``k``."""
    n, m = idx.shape
    rows = np.flatnonzero(member)
    out = np.zeros(rows.shape[0])
    short = np.zeros(rows.shape[0], np.bool_)
    buf = np.empty(k)
    for r in range(rows.shape[0]):
        i = rows[r]
        q = 0
        for j in range(1, m):
            if q == k:
                break
            o = idx[i, j]
            if o >= n or not member[o]:
                continue
            buf[q] = h[o]
            q += 1
        if q < k:
            short[r] = True
        else:
            out[r] = sorted_middle(buf, k, net)
    return out, short


@lru_cache(maxsize=1)
def _ratio_table() -> tuple[np.ndarray, np.ndarray]:
    r = np.linspace(0.0, 4.0, 401)
    return r, np.array([_ratio(x) for x in r])


def _ratio(r: float) -> float:
    """band_edges width / true width of a unit strip blurred by a Gaussian of sigma ``r`` (exact CDF)."""
    x = np.linspace(-0.5 - 7.0 * r, 0.5 + 7.0 * r, 8001)
    if r == 0:
        cdf = np.clip(x + 0.5, 0.0, 1.0)
    else:
        a, b = (x + 0.5) / r, (x - 0.5) / r
        # CDF of U(-1/2, 1/2) + N(0, r^2): r [a Phi(a) + phi(a) - b Phi(b) - phi(b)]
        cdf = r * (a * norm.cdf(a) + norm.pdf(a) - b * norm.cdf(b) - norm.pdf(b))
    left, right = edges_from_quantiles(*np.interp([0.1, 0.3, 0.7, 0.9], cdf, x))
    return float(right - left)


def quantile_width_ratio(r: np.ndarray | float) -> np.ndarray:
    """:func:`~laiflow.geometry.leaf.margins.band_edges` width of a blurred strip over its true width.

    Parameters
    ----------
    r : float or ndarray
        Blur sigma over the strip's true width.

    Returns
    -------
    ndarray
        1 at ``r = 0``; it grows like ``3.3 r`` for large ``r`` (past the table, linearly).

    Examples
    --------
    >>> np.round(quantile_width_ratio([0.0, 0.1, 0.3]), 3).tolist()
    [1.0, 1.03, 1.396]
    """
    rr, ww = _ratio_table()
    x = np.asarray(r, float)
    slope = (ww[-1] - ww[-2]) / (rr[-1] - rr[-2])
    return np.where(x <= rr[-1], np.interp(x, rr, ww), ww[-1] + slope * (x - rr[-1]))


def deconvolved_width(measured: np.ndarray | float, sigma: float) -> np.ndarray:
    """True width of a strip from its blurred :func:`~laiflow.geometry.leaf.margins.band_edges` width.

    Solves ``measured = W quantile_width_ratio(sigma / W)`` for ``W`` (its right side grows with
    ``W``), by bisection.

    Parameters
    ----------
    measured : float or ndarray, metres
        Band widths (NaN stays NaN).
    sigma : float, metres
        Standard deviation of the blur across the margin.

    Returns
    -------
    ndarray, metres

    Examples
    --------
    A 4 cm strip blurred by 5 mm reads about 4.2 cm wide; back again:

    >>> wq = 0.04 * float(quantile_width_ratio(0.005 / 0.04))
    >>> round(wq, 4), round(float(deconvolved_width(wq, 0.005)), 4)
    (0.0424, 0.04)
    """
    m = np.atleast_1d(np.asarray(measured, float))
    out = np.full(m.shape, np.nan)
    ok = np.isfinite(m) & (m > 0)
    if sigma <= 0:
        out[ok] = m[ok]
        return out.reshape(np.shape(measured))
    rr, ww = _ratio_table()
    out[ok] = _bisect_widths(np.ascontiguousarray(m[ok]), float(sigma), rr, ww)
    return out.reshape(np.shape(measured))


@numba.njit(cache=True, nogil=True)
def _bisect_widths(m: np.ndarray, sigma: float, rr: np.ndarray, ww: np.ndarray) -> np.ndarray:  # pragma: no cover
    """:func:`deconvolved_width`'s 60 bisection steps per width (compiled), with
    :func:`quantile_width_ratio` on its table (``rr``, ``ww``) as numpy evaluates it."""
    slope = (ww[-1] - ww[-2]) / (rr[-1] - rr[-2])
    out = np.empty(m.shape[0])
    for i in range(m.shape[0]):
        lo, hi = 0.0, m[i]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            x = sigma / max(mid, 1e-300)
            ratio = np.interp(x, rr, ww) if x <= rr[-1] else ww[-1] + slope * (x - rr[-1])
            if mid * ratio < m[i]:
                lo = mid
            else:
                hi = mid
        out[i] = 0.5 * (lo + hi)
    return out
