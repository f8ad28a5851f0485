"""Where a leaf ends: robust extremes, band margins and the blur of the margins.

* :func:`robust_end`: extreme of a 1-D sample (base and tip along the
  midrib), immune to a few floaters;
* :func:`band_edges`: mean left and right margin of each band along ``s``;
* :func:`margin_blur`: how far a provisional outline lies outside the true
  margin when the points are blurred across it (multi-view-stereo depth
  noise along oblique rays spreads points a few mm past the margin), measured
  from the points themselves by conservation of mass;
* :func:`slab_inliers`: which points lie on the blade's slab (not floaters,
  not isolated), and :func:`surface_spacing`, the in-surface point spacing
  (duplicated points count once);
* :func:`working_set`: the points a dense leaf is measured on (an area does
  not need 20 000 points: a uniform random thinning to a budget keeps every
  density ratio the estimators rely on, at a fraction of the cost).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError

__all__ = ["robust_end", "band_edges", "MarginBlur", "margin_blur", "slab_inliers", "surface_spacing",
           "SLAB_NEIGHBOURS", "WORK_POINTS", "working_set", "spacing_and_slab"]

logger = logging.getLogger(__name__)


def _workers(n: int) -> int:
    """cKDTree threads: all cores for big queries, one for leaf-sized ones (thread start-up dominates)."""
    return -1 if n > 20000 else 1


#: Smallest measured blur (in spacings) taken as blur rather than sampling, see :func:`margin_blur`.
BLUR_MIN_SPACINGS = 0.5

#: Distinct point locations a leaf is measured on (denser leaves are thinned to about this many).
WORK_POINTS = 3200

_M1, _M2, _M3 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9)


def _unit_hash(points: np.ndarray, salt: int) -> np.ndarray:
    """A uniform number in [0, 1) per point, a function of its place in the leaf (and ``salt``) only.

    SplitMix64 finaliser of the mixed grid coordinates: duplicated points get
    the same number, so a thinning by it keeps or drops every copy of a
    location together, does not depend on the order of the rows, and picks
    the same points of a scaled or translated copy of the leaf.
    """
    pts = np.asarray(points, dtype=np.float64)
    lo = pts.min(axis=0)
    ext = max(float(np.max(pts.max(axis=0) - lo)), 1e-300)
    # integer coordinates on a grid of 2**-24 of the extent: a scaled or moved copy of
    # the leaf hashes alike (float rounding is far below the grid step)
    b = np.floor((pts - lo) * (2.0**24 / ext)).astype(np.int64).view(np.uint64)
    x = (b[:, 0] * _M1) ^ (b[:, 1] * _M2) ^ (b[:, 2] * _M3) ^ np.uint64(salt)
    x ^= x >> np.uint64(30)
    x *= np.uint64(0xBF58476D1CE4E5B9)
    x ^= x >> np.uint64(27)
    x *= np.uint64(0x94D049BB133111EB)
    x ^= x >> np.uint64(31)
    return (x >> np.uint64(11)).astype(np.float64) * 2.0**-53


def working_set(points: np.ndarray, *, max_points: int | None = WORK_POINTS,
                rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """The points a leaf is measured on: all of them, or a uniform random thinning to a budget.

    Every distinct location is kept independently with the same probability
    ``p``, set so that about ``max_points`` distinct locations stay (points
    beyond them only refine a surface that is already resolved: the lattice
    has ~150 nodes, the outline a few hundred boundary points). A
    Bernoulli thinning is a lower-density sample of the same distribution,
    so the density ratios the estimators rely on (plateau against margin in
    :func:`margin_blur`, the half cells of the outline, the slab test) hold
    as they did; only the spacing grows, by ``sqrt(1 / p)``. The choice is
    by a hash of each point's coordinates salted from ``rng``: copies of a
    location stay together and the set does not depend on the row order.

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
        return np.abs(h) <= max(3.5 * sigma_h, 2.0 * spacing)
    st = np.column_stack([s, t])
    _, nb = cKDTree(st).query(st, k=SLAB_NEIGHBOURS + 1, workers=_workers(n))
    r = h - np.median(h[nb[:, 1:]], axis=1)
    sig = 1.4826 * float(np.median(np.abs(r)))
    near = np.abs(r) <= max(3.5 * sig, 2.0 * spacing)
    inlier = near.copy()
    if near.sum() > 4:
        sn = st[near]
        d = cKDTree(sn).query(sn, k=3, workers=_workers(len(sn)))[0]
        if not d[:, 1].all():  # duplicated points: the neighbours are distinct locations
            loc, inv = np.unique(sn, axis=0, return_inverse=True)
            d = np.full((len(loc), 3), np.inf)
            if len(loc) > 2:
                d = cKDTree(loc).query(loc, k=3, workers=_workers(len(loc)))[0]
            d = d[inv.ravel()]
        inlier[near] = (d[:, 1] <= 3.0 * spacing) & (d[:, 2] <= 6.0 * spacing)
    return inlier


def _first_in(dist: np.ndarray, idx: np.ndarray, member: np.ndarray, need: int) -> np.ndarray:
    """Distances to the ``need`` nearest neighbours (columns 1.. of a kNN table) that are ``member``s; inf if fewer."""
    d = np.where(member[idx[:, 1:]], dist[:, 1:], np.inf)
    return np.sort(d, axis=1)[:, :need]


def spacing_and_slab(s: np.ndarray, t: np.ndarray, h: np.ndarray, near: np.ndarray, *, sigma_h: float
                     ) -> tuple[float, np.ndarray]:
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
    """
    n = len(s)
    st = np.column_stack([s, t])
    if n <= SLAB_NEIGHBOURS + 1:
        sp = surface_spacing(st[near])
        return sp, slab_inliers(s, t, h, spacing=sp, sigma_h=sigma_h)
    dist, idx = cKDTree(st).query(st, k=SLAB_NEIGHBOURS + 1, workers=_workers(n))
    if not dist[:, 1].all():  # duplicated points: the distinct-location rules of the two functions
        sp = surface_spacing(st[near])
        return sp, slab_inliers(s, t, h, spacing=sp, sigma_h=sigma_h)
    d1 = _first_in(dist[near], idx[near], near, 1)[:, 0]
    miss = ~np.isfinite(d1)
    if miss.any():
        sn = st[near]
        d1[miss] = cKDTree(sn).query(sn[miss], k=2, workers=1)[0][:, 1]
    sp = float(np.median(d1)) if d1.size >= 2 else 0.0
    if sp <= 0:
        return sp, slab_inliers(s, t, h, spacing=sp, sigma_h=sigma_h)
    r = h - np.median(h[idx[:, 1:]], axis=1)
    sig = 1.4826 * float(np.median(np.abs(r)))
    slab = np.abs(r) <= max(3.5 * sig, 2.0 * sp)
    inlier = slab.copy()
    if slab.sum() > 4:
        d = _first_in(dist[slab], idx[slab], slab, 2)
        miss = ~np.isfinite(d[:, 1])
        if miss.any():
            ss = st[slab]
            d[miss] = cKDTree(ss).query(ss[miss], k=3, workers=1)[0][:, 1:]
        inlier[slab] = (d[:, 0] <= 3.0 * sp) & (d[:, 1] <= 6.0 * sp)
    return sp, inlier


def surface_spacing(st: np.ndarray) -> float:
    """Median distance from a point of ``st`` ((n, 2), metres) to its nearest distinct neighbour.

    Duplicated points (merged scans, SfM output) are one location, as in
    :func:`laiflow.geometry.spacing.point_spacing`; 0 when there are fewer
    than two distinct points.
    """
    if len(st) < 2:
        return 0.0
    d1 = cKDTree(st).query(st, k=2, workers=_workers(len(st)))[0][:, 1]
    if not d1.all():
        loc = np.unique(st, axis=0)
        if len(loc) < 2:
            return 0.0
        d1 = cKDTree(loc).query(loc, k=2, workers=_workers(len(loc)))[0][:, 1]
    return float(np.median(d1))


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
    """
    v = np.sort(np.asarray(x, float) * side)[::-1]
    if v.size == 0:
        raise InputError("cannot find the end of an empty sample; pass a leaf with points")
    k = int(min(k, v.size))
    m = int(min(v.size, max(10 * k, v.size // 40)))
    if m - k < 3:
        return float(side * v[0])
    j = np.arange(k, m + 1, dtype=float)
    y = v[k - 1:m]
    p = np.linspace(0.5, 1.0, 11)[:, None]
    z = j[None, :] ** p  # (P, J)
    zc = z - z.mean(axis=1, keepdims=True)
    slope = -np.sum(zc * (y - y.mean()), axis=1) / np.sum(zc * zc, axis=1)  # A >= 0 expected
    e = y.mean() + slope * z.mean(axis=1)
    res = np.sum((y[None, :] - (e[:, None] - slope[:, None] * z)) ** 2, axis=1)
    best = int(np.argmin(np.where(slope >= 0, res, np.inf))) if np.any(slope >= 0) else 0
    # never beyond what the exact law allows from the extremes (p >= 0.5):
    # a noisy fit must not extrapolate a blunt end past its last points
    cap = v[0] + 3.0 * (v[0] - v[k - 1])
    return float(side * np.clip(e[best], v[k - 1], cap))


def band_edges(s: np.ndarray, t: np.ndarray, bounds: np.ndarray, *, min_points: int = 8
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
    """
    nb = len(bounds) - 1
    band = np.searchsorted(bounds, s, side="right") - 1
    keep = (band >= 0) & (band < nb)
    band, tv = band[keep], t[keep]
    order = np.lexsort((tv, band))
    tv, band = tv[order], band[order]
    count = np.bincount(band, minlength=nb)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])

    def q(p: float) -> np.ndarray:
        # plotting position p (n + 1): the order statistic whose expectation is the p-quantile
        pos = start + np.clip(p * (count + 1) - 1, 0, np.maximum(count - 1, 0))
        lo = np.floor(pos).astype(int)
        hi = np.minimum(lo + 1, start + np.maximum(count - 1, 0))
        lo, hi = np.clip(lo, 0, max(len(tv) - 1, 0)), np.clip(hi, 0, max(len(tv) - 1, 0))
        if len(tv) == 0:
            return np.full(nb, np.nan)
        return tv[lo] + (pos - np.floor(pos)) * (tv[hi] - tv[lo])

    q10, q30, q70, q90 = q(0.1), q(0.3), q(0.7), q(0.9)
    right = q90 + 0.5 * (q90 - q70)
    left = q10 - 0.5 * (q30 - q10)
    bad = count < min_points
    right[bad], left[bad] = np.nan, np.nan
    return left, right, count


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


def margin_blur(s: np.ndarray, t: np.ndarray, s_bands: np.ndarray, left: np.ndarray, right: np.ndarray, *,
                spacing: float, iterations: int = 10) -> MarginBlur:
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
    three windows per side (the tip, a narrow base) are left out. When no
    band is wide enough (narrow blades, sparse points), the plateau is taken
    in the middle of each band instead (:func:`_centre_offset`; ``n_sides``
    is then minus the number of bands used). The offset is applied however
    small the blur: without blur it is the sampling error of the half-cell gap
    (zero in expectation), and zeroing blurs below one spacing left the
    outline a blur outside the margin on sparse or thinned leaves (truth-
    labelled exp1-6 leaves: SOM mean error +3.1 % with the cut, +2.2 % without).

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
    for _ in range(max(int(iterations), 1)):
        wide = np.isfinite(half) & (half >= 3.0 * w)
        sel = wide[i] & np.isfinite(u) & (u >= -2.0 * w)
        plate = sel & (u < -w)
        n_sides = int(np.unique(key[sel]).size)
        n_plate = int(plate.sum())
        if n_sides < 3 or n_plate < 12:
            break
        # ratio of pooled sums (a per-side ratio of small counts is biased)
        x = u[sel & ~plate] + w
        m0 = w * x.size / n_plate
        m2 = w * float(np.sum(x * x)) / n_plate
        sig = float(np.sqrt(max(m2 - m0**3 / 3.0, 0.0) / max(m0, 1e-300)))
        out = MarginBlur(m0 - w, sig, n_sides, w)
        if 3.0 * sig <= w:
            break
        w = 3.0 * sig
    if out.n_sides == 0 or 3.0 * out.blur_m > out.window_m:
        # too narrow for a plateau inside each margin: the plateau is the middle of the blade
        out = _centre_offset(i, tt, lo, hi, left, right, out)
    elif out.blur_m < BLUR_MIN_SPACINGS * spacing:
        # too small to tell from the sampling, which the half-cell gap already models
        out = MarginBlur(0.0, out.blur_m, out.n_sides, out.window_m)
    logger.debug("margin blur %.3g m, offset %.3g m over %d band sides", out.blur_m, out.offset_m, out.n_sides)
    return out


def _centre_offset(i: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, left: np.ndarray,
                   right: np.ndarray, prev: MarginBlur) -> MarginBlur:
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
