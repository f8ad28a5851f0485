"""Where a leaf ends: robust extremes, band margins and the blur of the margins.

* :func:`robust_end`: extreme of a 1-D sample (base and tip along the
  midrib), immune to a few floaters;
* :func:`band_edges`: mean left and right margin of each band along ``s``;
* :func:`margin_blur`: how far a provisional outline lies outside the true
  margin when the points are blurred across it (multi-view-stereo depth
  noise along oblique rays spreads points a few mm past the margin), measured
  from the points themselves by conservation of mass.

The working set and the slab test live in :mod:`laiflow.geometry.leaf.working_set`.
The measurements behind the constants below are in ``docs/method.md`` (Leaf area, Margin blur).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache
from typing import TypeVar

import numba
import numpy as np

from laiflow.errors import InputError

__all__ = ["MarginBlur", "band_edges", "edges_from_quantiles", "margin_blur", "robust_end"]

logger = logging.getLogger(__name__)

_Q = TypeVar("_Q", np.ndarray, float)  # a band's quantiles: arrays (bands) or floats (one)


#: Smallest measured blur (in spacings) taken as blur rather than sampling, see :func:`margin_blur`.
BLUR_MIN_SPACINGS = 0.5

#: Plateau window over three blurs below which :func:`margin_blur` starts handing over to the
#: middle-of-the-blade plateau (wholly at 0: linear in between, wholly the margin plateau at 1).
BLEND_FROM = 0.8

#: Band sides over which the margin plateau's offset is taken whole; fewer hand over to the middle.
FULL_SIDES = 24

#: Half-widths, in plateau windows, a band needs for the margin plateau (its window ``[-2 w, -w]``
#: then stays a window clear of the blade's middle); two is the geometric least. Chosen on the
#: ``tune`` family (exp1-6 seed 0, default flow, plant height given; ``benchmarks/ledger.py
#: --wide-windows 2 3``): median per-leaf error 2.1/3.2/6.4/4.2/5.1/6.0 % with 2 against
#: 2.6/4.0/12.0/6.6/6.7/7.1 % with 3, better on every scene. It lowers the totals, which the flow
#: under-counts (leaves and parts segmentation misses): -1.1/+0.2/-3.4/-1.6/-5.9/-5.5 % against
#: -0.1/+0.7/-2.3/-1.4/-5.6/-4.4 %. exp5 and exp6 miss the 3 % total target with either value;
#: with 2, exp3 misses it too. 3 had been kept to meet that target (an estimator bias offsetting
#: segmentation's losses); the cause is segmentation's share (issues 11, 12), not this constant.
WIDE_WINDOWS = 2.0


def robust_end(x: np.ndarray, *, side: int = 1, k: int = 3) -> float:
    """Robust extreme of a 1-D sample: where its support ends.

    The ``j``-th most extreme value of a density that vanishes like
    ``(e - x)**gamma`` at its end ``e`` (``gamma = 0``: a blunt end such as a
    strip's, ``gamma ~ 1``: a pointed tip whose width shrinks linearly) sits
    at ``e - A j**p`` with ``p = 1 / (gamma + 1)``. The order statistics
    ``j = k .. m`` (the ``k - 1`` most extreme are skipped, so that many
    floaters cannot move the end) are fitted by least squares for ``p`` on a
    grid in [0.5, 1] and the best fit's ``e`` is returned, capped at
    ``x_(1) + 3 (x_(1) - x_(k))`` (twice what an exact law with ``p >= 0.5``
    allows, so a noisy fit cannot run away past a blunt end).

    Parameters
    ----------
    x : (n,) ndarray of float
    side : {1, -1}
        1 for the upper end, -1 for the lower.
    k : int
        Order statistic the fit starts at (the ``k - 1`` most extreme values are skipped).

    Returns
    -------
    float
        The end, in the unit of ``x``.

    Examples
    --------
    The upper end of 2000 uniform values on [0, 1], and of the same with two floaters:

    >>> x = np.random.default_rng(0).random(2000)
    >>> round(robust_end(x), 2), round(robust_end(np.r_[x, 1.3, 1.6]), 2)
    (1.0, 1.0)
    """
    xs = np.asarray(x, float).ravel() * side
    if xs.size == 0:
        raise InputError("cannot find the end of an empty sample; pass a leaf with points")
    k = int(min(k, xs.size))
    m = int(min(xs.size, max(10 * k, xs.size // 40)))
    # only the m most extreme are used: them, in descending order
    v = np.sort(xs if m == xs.size else np.partition(xs, xs.size - m)[xs.size - m :])[::-1]
    if m - k < 3:
        return float(side * v[0])
    # the fit for each p (compiled, numpy's arithmetic and summation order: see _end_fit)
    e_best = _end_fit(np.ascontiguousarray(v[k - 1 : m]), _order_powers(k, m))
    # never beyond what the exact law allows from the extremes (p >= 0.5):
    # a noisy fit must not extrapolate a blunt end past its last points
    cap = v[0] + 3.0 * (v[0] - v[k - 1])
    return float(side * np.clip(e_best, v[k - 1], cap))


@lru_cache(maxsize=256)
def _order_powers(k: int, m: int) -> np.ndarray:
    """``j ** p`` for the order statistics ``j = k .. m`` and the 11 exponents ``p`` in [0.5, 1], (11, J)."""
    j = np.arange(k, m + 1, dtype=float)
    z = j[None, :] ** np.linspace(0.5, 1.0, 11)[:, None]
    z.flags.writeable = False
    return z


@numba.njit(cache=True, nogil=True)
def _pairwise_sum(a: np.ndarray) -> float:  # pragma: no cover - compiled
    """``numpy.add.reduce`` of a contiguous float64 vector, in numpy's pairwise order (blocks of 8, halves past 128)."""
    n = a.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r = a[:8].copy()
        i = 8
        while i < n - (n % 8):
            for q in range(8):
                r[q] += a[i + q]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(a[:n2]) + _pairwise_sum(a[n2:])


@numba.njit(cache=True, nogil=True)
def _end_fit(y: np.ndarray, z: np.ndarray) -> float:  # pragma: no cover - compiled
    """:func:`robust_end`'s least-squares fit of ``y = e - A z_p`` for each row ``z_p`` of ``z``: the ``e`` of
    the best fit with ``A >= 0`` (of the first row when none has), as the numpy expressions computed it:

    ``zc = z - z.mean(1)``; ``A = -sum(zc (y - mean(y))) / sum(zc zc)``; ``e = mean(y) + A mean(z)``;
    residual ``sum((y - (e - A z))**2)``.
    """
    P, J = z.shape
    ym = _pairwise_sum(y) / J
    dy = y - ym
    best_res, any_ok = np.inf, False
    e0 = 0.0
    buf = np.empty(J)
    buf2 = np.empty(J)
    e_best = 0.0
    for p in range(P):
        zm = _pairwise_sum(z[p]) / J
        for q in range(J):
            zc = z[p, q] - zm
            buf[q] = zc * dy[q]
            buf2[q] = zc * zc
        slope = -_pairwise_sum(buf) / _pairwise_sum(buf2)
        e = ym + slope * zm
        if p == 0:
            e0 = e
        for q in range(J):
            d = y[q] - (e - slope * z[p, q])
            buf[q] = d * d
        res = _pairwise_sum(buf)
        # argmin over the rows with slope >= 0 (others inf): the first of equal residuals
        if slope >= 0:
            if not any_ok or res < best_res:
                best_res, e_best = res, e
            any_ok = True
    return e_best if any_ok else e0


def edges_from_quantiles(q10: _Q, q30: _Q, q70: _Q, q90: _Q) -> tuple[_Q, _Q]:
    """The margins :func:`band_edges` reads from a band's quantiles of ``t``: ``(left, right)``.

    ``q10 - (q30 - q10) / 2`` and ``q90 + (q90 - q70) / 2``: exact for a density uniform over
    the band's outer 30 % (the blur model of :mod:`laiflow.geometry.leaf.blur` uses the same rule).

    >>> edges_from_quantiles(-0.4, -0.2, 0.2, 0.4)
    (-0.5, 0.5)
    """
    return q10 - 0.5 * (q30 - q10), q90 + 0.5 * (q90 - q70)


def band_edges(
    s: np.ndarray, t: np.ndarray, bounds: np.ndarray, *, min_points: int = 8
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean left and right margin of the blade in each band of ``s``.

    The outer 10 % of a band's points are counted, not trusted one by one: the
    margin is ``q90 + (q90 - q70) / 2`` (right) and ``q10 - (q30 - q10) / 2``
    (left), with quantiles at the unbiased plotting positions ``p (n + 1)``:
    exact in expectation for a density that is uniform over the outer 30 % of
    the band, whatever lies further in (a hole in the middle of the blade does
    not push the margins out), and moved by a floater only as much as one
    point of density.

    Parameters
    ----------
    s, t : (n,) ndarray of float, metres
        Leaf coordinates of the (inlier) points.
    bounds : (B + 1,) ndarray of float
        Increasing band limits along ``s``.
    min_points : int
        Bands with fewer points get NaN.

    Returns
    -------
    left, right : (B,) ndarray of float, metres
    count : (B,) ndarray of int

    Examples
    --------
    A blade 8 cm wide, evenly filled, in two bands:

    >>> u = np.random.default_rng(0).random((4000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    >>> left, right, count = band_edges(u[:, 0], u[:, 1], np.array([0.0, 0.25, 0.5]))
    >>> np.round(left, 2).tolist(), np.round(right, 2).tolist(), count.tolist()
    ([-0.04, -0.04], [0.04, 0.04], [1993, 2007])
    """
    nb = len(bounds) - 1
    band = np.searchsorted(bounds, s, side="right") - 1
    # each band's t sorted, and its quantiles at the plotting positions (compiled: one pass)
    qs, count = _band_quantiles(
        np.ascontiguousarray(band, dtype=np.int64), np.ascontiguousarray(t, dtype=np.float64), nb, _EDGE_QUANTILES
    )
    left, right = edges_from_quantiles(qs[0], qs[1], qs[2], qs[3])
    bad = count < min_points
    right[bad], left[bad] = np.nan, np.nan
    return left, right, count


_EDGE_QUANTILES = np.array([0.1, 0.3, 0.7, 0.9])


@numba.njit(cache=True, nogil=True)
def _band_quantiles(
    band: np.ndarray, t: np.ndarray, nb: int, ps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Quantiles ``ps`` of ``t`` in each band ``0 .. nb - 1`` (points of other bands left out) at the
    plotting positions ``p (n + 1)`` (the order statistic whose expectation is the p-quantile,
    interpolated), and each band's count; as numpy computed them with the bands' t sorted
    (a band with no points reads its neighbour's first value, NaN with no points at all)."""
    count = np.zeros(nb, np.int64)
    for i in range(band.shape[0]):
        if 0 <= band[i] < nb:
            count[band[i]] += 1
    start = np.zeros(nb, np.int64)
    for b in range(1, nb):
        start[b] = start[b - 1] + count[b - 1]
    total = start[nb - 1] + count[nb - 1] if nb > 0 else 0
    tv = np.empty(total)
    fill = start.copy()
    for i in range(band.shape[0]):
        b = band[i]
        if 0 <= b < nb:
            tv[fill[b]] = t[i]
            fill[b] += 1
    for b in range(nb):
        tv[start[b] : start[b] + count[b]] = np.sort(tv[start[b] : start[b] + count[b]])
    out = np.full((ps.shape[0], nb), np.nan)
    if total == 0:
        return out, count
    top = total - 1
    for j in range(ps.shape[0]):
        p = ps[j]
        for b in range(nb):
            last = max(count[b] - 1, 0)
            pos = start[b] + min(max(p * (count[b] + 1) - 1, 0.0), float(last))
            fl = np.floor(pos)
            lo = int(fl)
            hi = min(lo + 1, start[b] + last)
            lo, hi = min(max(lo, 0), top), min(max(hi, 0), top)
            out[j, b] = tv[lo] + (pos - fl) * (tv[hi] - tv[lo])
    return out, count


@dataclass(frozen=True)
class MarginBlur:
    """How far a provisional outline lies from the true margin, see :func:`margin_blur`.

    Attributes
    ----------
    offset_m : float
        Distance to move the provisional margins outward (negative: inward), metres.
    blur_m : float
        Standard deviation of the blur across the margin, metres (NaN if unmeasured).
    n_sides : int
        Band sides (one margin of one band) measured; 0 when the blade is too
        narrow for the blur and ``offset_m`` is 0.
    window_m : float
        Width of the plateau window used (at least three blurs), metres.
    """

    offset_m: float
    blur_m: float
    n_sides: int
    window_m: float


def margin_blur(
    s: np.ndarray,
    t: np.ndarray,
    s_bands: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    *,
    spacing: float,
    iterations: int = 10,
) -> MarginBlur:
    """Measure the offset of provisional margins from the true ones, by conservation of mass.

    Depth noise along oblique rays spreads a blade's points past its margins,
    so any outline hugging the outermost points (an alpha shape) lies outside
    the true margin by about a blur. Blurring moves points but keeps their
    number: with the provisional margin ``e`` of a band side and the
    coordinate ``u`` of its points measured outward from it, the points with
    ``u > -w`` are, in units of the plateau density ``lambda`` (points per unit
    ``t`` measured between ``u = -2 w`` and ``-w``), exactly the width ``w +
    offset`` of blade beyond ``u = -w``, whatever the shape of the blur, as
    long as the blur does not reach back to ``-w``. Pooled over every band
    side (as a ratio of sums: per-side ratios of small counts are biased)
    this gives the mean offset; the second moment gives the blur
    ``sigma`` (a step blurred by a kernel of variance ``sigma**2``), and the
    window is widened to ``w = 3 sigma`` until it holds. Bands narrower than
    :data:`WIDE_WINDOWS` (2) windows per side (the tip, a narrow base) are
    left out. When no
    band is wide enough (narrow blades, sparse points), the plateau is taken
    in the middle of each band instead (:func:`_centre_offset`; ``n_sides``
    is then minus the number of bands used); so it is, in part, when the
    widening stops short of ``3 sigma`` (the bands ran out of width): the two
    offsets are mixed linearly in ``w / (3 sigma)`` from :data:`BLEND_FROM`
    (the middle's alone) to 1 (the margins' alone), so that the offset does
    not jump between the two on a float-rounding change of ``sigma``; and in
    ``(n_sides - 3) / (FULL_SIDES - 3)``, as few band sides give a noisy
    offset (:data:`FULL_SIDES` and more: the margins' alone). Only a
    blur under :data:`BLUR_MIN_SPACINGS` spacings is taken as sampling
    (offset 0): without blur the offset is the sampling error of the half-cell
    gap (zero in expectation).

    Parameters
    ----------
    s, t : (n,) ndarray of float, metres
        Leaf coordinates of the (inlier) points.
    s_bands : (B,) ndarray of float, metres
        Equally spaced band centres along ``s`` (B >= 2).
    left, right : (B,) ndarray of float, metres
        Provisional margins at the band centres (NaN where missing).
    spacing : float
        In-surface point spacing, metres; the first window is 4 spacings.
    iterations : int
        Window widenings.

    Returns
    -------
    MarginBlur
    """
    nb = len(s_bands)
    w = 4.0 * float(spacing)
    if nb < 2 or w <= 0:
        return MarginBlur(0.0, float("nan"), 0, w)
    ds = float(s_bands[1] - s_bands[0])
    i = np.rint((np.asarray(s, float) - s_bands[0]) / ds).astype(np.int64)
    ok = (i >= 0) & (i < nb)
    i, tt, ss = i[ok], np.asarray(t, float)[ok], np.asarray(s, float)[ok]
    # margins interpolated along s (a slanted margin must not smear the profile)
    fin = np.isfinite(left) & np.isfinite(right)
    if fin.sum() < 2:
        return MarginBlur(0.0, float("nan"), 0, w)
    lo = np.where(fin[i], np.interp(ss, s_bands[fin], left[fin]), np.nan)
    hi = np.where(fin[i], np.interp(ss, s_bands[fin], right[fin]), np.nan)
    rside = tt >= 0.5 * (lo + hi)
    u = np.where(rside, tt - hi, lo - tt)
    key = 2 * i + rside
    half = 0.5 * (right - left)
    out = MarginBlur(0.0, float("nan"), 0, w)
    uc, ic, kc = np.ascontiguousarray(u), np.ascontiguousarray(i), np.ascontiguousarray(key)
    for _ in range(max(int(iterations), 1)):
        # the band sides wide enough for the window, their points within 2 windows of the margin:
        # distinct sides, plateau points, and the count and sum of squares of the rest (compiled)
        n_sides, n_plate, n_x, sxx = _plateau_sums(uc, ic, kc, np.ascontiguousarray(half), float(w), 2 * nb)
        if n_sides < 3 or n_plate < 12:
            break
        # ratio of pooled sums (a per-side ratio of small counts is biased)
        m0 = w * n_x / n_plate
        m2 = w * sxx / n_plate
        sig = float(np.sqrt(max(m2 - m0**3 / 3.0, 0.0) / max(m0, 1e-300)))
        out = MarginBlur(m0 - w, sig, n_sides, w)
        if 3.0 * sig <= w:
            break
        w = 3.0 * sig
    if out.n_sides == 0:
        # too narrow for a plateau inside each margin: the plateau is the middle of the blade
        out = _centre_offset(i, tt, lo, hi, left, right, out)
    else:
        if out.blur_m < BLUR_MIN_SPACINGS * spacing:
            # too small to tell from the sampling, which the half-cell gap already models
            out = MarginBlur(0.0, out.blur_m, out.n_sides, out.window_m)
        # Hand over to the middle's plateau gradually (see the docstring): a plain switch at
        # 3 sigma = w let an area jump on a float-rounding change (docs/method.md, Margin blur).
        ratio = out.window_m / max(3.0 * out.blur_m, 1e-300)
        lam = float(np.clip((ratio - BLEND_FROM) / (1.0 - BLEND_FROM), 0.0, 1.0))
        lam *= float(np.clip((out.n_sides - 3) / (FULL_SIDES - 3), 0.0, 1.0))
        if lam < 1.0:
            cen = _centre_offset(i, tt, lo, hi, left, right, out)
            if cen is not out:
                out = MarginBlur(
                    lam * out.offset_m + (1.0 - lam) * cen.offset_m,
                    out.blur_m,
                    out.n_sides if lam > 0 else cen.n_sides,
                    out.window_m if lam > 0 else cen.window_m,
                )
    logger.debug("margin blur %.3g m, offset %.3g m over %d band sides", out.blur_m, out.offset_m, out.n_sides)
    return out


@numba.njit(cache=True, nogil=True)
def _plateau_sums(
    u: np.ndarray, i: np.ndarray, key: np.ndarray, half: np.ndarray, w: float, n_keys: int
) -> tuple[int, int, int, float]:  # pragma: no cover - compiled
    """:func:`margin_blur`'s sums for the window ``w``, as its numpy expressions computed them.

    Points of the bands whose half-width is at least :data:`WIDE_WINDOWS` windows, with
    ``u >= -2 w``: the number of distinct band sides among them, of plateau points (``u < -w``),
    and of the others, with ``sum(x * x)`` of ``x = u + w`` over those (numpy's pairwise order,
    in row order)."""
    seen = np.zeros(n_keys, np.bool_)
    n_sides, n_plate = 0, 0
    x = np.empty(u.shape[0])
    n_x = 0
    for p in range(u.shape[0]):
        hb = half[i[p]]
        if not (np.isfinite(hb) and hb >= WIDE_WINDOWS * w):
            continue
        up = u[p]
        if not (np.isfinite(up) and up >= -2.0 * w):
            continue
        if not seen[key[p]]:
            seen[key[p]] = True
            n_sides += 1
        if up < -w:
            n_plate += 1
        else:
            v = up + w
            x[n_x] = v * v
            n_x += 1
    return n_sides, n_plate, n_x, _pairwise_sum(x[:n_x])


def _centre_offset(
    i: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, left: np.ndarray, right: np.ndarray, prev: MarginBlur
) -> MarginBlur:
    """Offset of narrow blades: plateau density in the middle of each band, mass of the whole band.

    A blade of width ``W`` blurred across keeps its ``n`` points and, while
    the blur stays a few sigma short of its middle, its density ``lambda`` there:
    ``W = n / lambda``. ``lambda`` is counted within a quarter of the median
    provisional half-width of each band's middle; pooled over the bands as
    ratios of sums (density-weighted), the mean width minus the mean
    provisional width is twice the offset.
    """
    half = 0.5 * (right - left)
    ok = np.isfinite(half)
    if ok.sum() < 3:
        return prev
    c = 0.25 * float(np.median(half[ok]))
    wide = ok & (half >= 2.0 * c)
    sel = wide[i]
    mid = np.abs(t - 0.5 * (lo + hi)) < c
    n_mid = np.bincount(i[sel & mid], minlength=len(half)).astype(float)
    n_all = np.bincount(i[sel], minlength=len(half)).astype(float)
    if n_mid.sum() < 12 or c <= 0:
        return prev
    width = 2.0 * c * n_all.sum() / n_mid.sum()
    width_out = float(np.sum(n_mid[wide] * 2.0 * half[wide]) / n_mid.sum())
    return MarginBlur(0.5 * (width - width_out), prev.blur_m, -int(wide.sum()), 2.0 * c)
