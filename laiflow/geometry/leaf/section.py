"""Cupped and rolled cross-sections: the section's arc length where the leaf frame's profile cannot follow it.

The leaf frame's cross-section is a profile ``n = g(b)`` over the across direction
(:mod:`laiflow.geometry.leaf.fit`): one height per across position. A section that turns by more
than half a turn from margin to margin (a cupped whorl leaf past a half-pipe, a rolled one past a
full turn) is not such a function: its overhanging margins, and the far side of a closed roll,
fall onto the same ``b`` as the part beneath them, their ``t`` (the arc length along the profile)
folds back, and the outline in ``(s, t)`` is only as wide as the part the profile reaches. For a
whorl leaf of the generator 30 cm long that loses 13 % of the area at a 240 deg cup and 58 % at
a 360 deg roll (docs/method.md, Leaf area, Rolled and cupped sections).

:func:`section_arcs` measures the section from the points themselves, band by band along the
midrib: in each band the points' positions in the plane normal to the midrib (across ``b``,
normal ``n``, each at its own ``s``) get a circle (algebraic fit); the angle each point makes about
its centre is unwrapped from the widest angular gap (the section's opening), and the section's
angular extent is read off those angles' quantiles by the margin rule of
:func:`~laiflow.geometry.leaf.margins.band_edges`; times the points' median distance to the
centre, that is the section's arc length. Where the extent exceeds half a turn (the profile's
limit, :data:`HALF_TURN_DEG`), the band's arc length over its width in ``t`` (same quantile rule,
same points) is the factor by which the lattice misses the blade there (at least 1); elsewhere
the factor is 1 and nothing changes.

What the scan cannot show is not recovered: the inner turns of a blade rolled past a full turn
lie inside the outer one and are hidden from every camera, so a rolled blade is measured by its
visible outer turn (a 480 deg roll: about 360/480 of its area).
"""

from __future__ import annotations

import numpy as np

from laiflow.geometry.leaf.margins import edges_from_quantiles
from laiflow.geometry.leaf.model import LeafFrame, partition_quantile

__all__ = [
    "HALF_TURN_DEG",
    "HALF_TURN_SPREAD",
    "SECTION_BANDS",
    "SECTION_POINTS_PER_BAND",
    "SECTION_RADIUS_NOISE",
    "SECTION_RESOLVED",
    "SECTION_SPAN",
    "SectionArcs",
    "section_arcs",
]

#: Angular extent of a band's section (degrees) past which the frame's profile ``n = g(b)`` cannot
#: follow it: beyond half a turn the section overhangs its own chord and is no longer one height per
#: across position (geometry, not tuned).
HALF_TURN_DEG = 180.0

#: Inlier points per band of :func:`section_arcs` (60, as the blur deconvolution's bands: the angle
#: quantiles to a few degrees; not tuned), between :data:`SECTION_BANDS` bands from base to tip.
SECTION_POINTS_PER_BAND = 60

#: Fewest and most bands of :func:`section_arcs` (4, 20, as the blur deconvolution's; not tuned).
SECTION_BANDS = (4, 20)

#: Part of the leaf (relative arc length from the base) whose bands' median section decides whether
#: the leaf is cupped or rolled (0.1-0.9, as the blur deconvolution's :data:`~laiflow.geometry.area.som.DEBLUR_SPAN`:
#: the ends narrow to the noise; not tuned).
SECTION_SPAN = (0.1, 0.9)

#: Least share of a band section's spread off its line (the chord direction: its principal axis) that
#: its circle must explain, as a variance ratio (line residual over circle residual, both robust): 2
#: when the curvature's depth spreads the points as much as their noise does (signal equal to noise);
#: a flat blade's circle explains no more than its extra parameter does (ratio 1.1-1.4 on the
#: development blades of ``benchmarks/rolled_leaves.py``, cups 2.1-3.3, rolls 3.4-5.6). Not tuned:
#: the signal-equals-noise point, checked on those blades.
SECTION_RESOLVED = 2.0

#: Least ratio of a section's minor to major variance (its 2 x 2 covariance) a circular arc of half a
#: turn or more has: 1 - 8 / pi^2 (a half circle's; a wider arc's is larger, and noise only adds).
#: A leaf whose middle bands fall below it cannot be curled and gets no circles (geometry: a cheap
#: first test, 0.3 ms a leaf against 10 ms for the circles).
HALF_TURN_SPREAD = 1.0 - 8.0 / 3.141592653589793**2

#: Least radius of a band section's circle, in the leaf's normal noise sigmas, for the curl to be
#: resolved: a thinner ring is a blob of noise (a narrow blade doubled by a camera's pose error reads
#: as a 300 deg section of radius 1.3-1.5 sigma; development scenes exp2/exp3 seeds 7100-7101 with
#: the ``mvs-pose-5mm`` scan, leaves of 60-90 cm2 that gained 140-190 % without it). Chosen there;
#: it leaves closed rolls of the tune scan's whorl blades (radius 1.2-1.3 sigma) unmeasured.
SECTION_RADIUS_NOISE = 2.0

#: Fewest points of a band that gets a circle (fewer: no measurement; not tuned).
SECTION_MIN_POINTS = 12

#: A circle whose curvature times the points' spread is below this is a straight line (numerical).
_LINE = 1e-6

_QUANTILES = [0.1, 0.3, 0.7, 0.9]


class SectionArcs:
    """Per band along the midrib: centre ``s``, angular extent (radians), arc length and ``t`` width (metres),
    and the lattice factor: ``max(1, arc / width)`` on a :attr:`curled` leaf, else 1.

    ``middle``: the bands whose centre lies in :data:`SECTION_SPAN` of the leaf's length, which decide
    :attr:`curled`; ``resolved``: the bands whose circle explains their section (:data:`SECTION_RESOLVED`),
    the others count as flat in that decision.
    """

    def __init__(
        self,
        s: np.ndarray,
        extent: np.ndarray,
        arc: np.ndarray,
        width: np.ndarray,
        middle: np.ndarray,
        resolved: np.ndarray,
    ) -> None:
        self.s, self.extent, self.arc, self.width = s, extent, arc, width
        mid = np.where(resolved, np.nan_to_num(extent), 0.0)[middle] if np.any(middle) else np.zeros(1)
        #: the median section of the middle of the leaf turns past half a turn: the ends, where the
        #: blade narrows to its noise and a band's points are a blob any circle fits, do not decide
        self.curled = bool(np.median(mid) > np.radians(HALF_TURN_DEG))
        ok = np.isfinite(arc) & (width > 0)
        self.factor = np.where(ok & self.curled, np.maximum(arc / np.where(ok, width, 1.0), 1.0), 1.0)

    def at(self, s: np.ndarray) -> np.ndarray:
        """The factor at arc lengths ``s`` (linear between band centres, the end bands' beyond)."""
        if len(self.s) == 0:
            return np.ones(np.shape(s))
        return np.interp(s, self.s, self.factor)


def _circle(b: np.ndarray, n: np.ndarray) -> tuple[float, float] | None:
    """Centre of the points' circle (Taubin's algebraic fit, which goes to infinity on straight points),
    or None when they are (nearly) straight."""
    mb, mn = float(np.mean(b)), float(np.mean(n))
    x, y = b - mb, n - mn
    z = x * x + y * y
    zm = float(np.mean(z))
    if zm <= 0:
        return None
    z0 = (z - zm) / (2.0 * np.sqrt(zm))
    a = np.linalg.svd(np.column_stack([z0, x, y]), full_matrices=False)[2][-1]
    a0 = a[0] / (2.0 * np.sqrt(zm))
    if abs(a0) * np.sqrt(zm) < _LINE:  # a radius a million times the spread: a line
        return None
    return mb - 0.5 * a[1] / a0, mn - 0.5 * a[2] / a0


def _spread_ratio(b: np.ndarray, n: np.ndarray, band: np.ndarray, n_bands: int) -> np.ndarray:
    """Per band, the minor over the major variance of the points' (b, n) (NaN with too few points)."""
    cnt = np.bincount(band, minlength=n_bands).astype(float)
    ok = cnt >= SECTION_MIN_POINTS
    c = np.maximum(cnt, 1.0)
    mb, mn = np.bincount(band, b, n_bands) / c, np.bincount(band, n, n_bands) / c
    vb = np.bincount(band, b * b, n_bands) / c - mb * mb
    vn = np.bincount(band, n * n, n_bands) / c - mn * mn
    cv = np.bincount(band, b * n, n_bands) / c - mb * mn
    half, det = 0.5 * (vb + vn), vb * vn - cv * cv
    root = np.sqrt(np.maximum(half * half - det, 0.0))
    return np.where(ok, (half - root) / np.maximum(half + root, 1e-300), np.nan)


def _mad(x: np.ndarray) -> float:
    """1.4826 x the median absolute deviation from the median (a robust standard deviation)."""
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def _off_line(b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Signed distance of each point to the points' principal axis (their best line)."""
    x = np.column_stack([b - np.mean(b), n - np.mean(n)])
    minor = np.linalg.eigh(x.T @ x)[1][:, 0]
    return x @ minor


def _radius(r: np.ndarray) -> float:
    """The section's radius from its points' distances to the centre: their median, less their own
    radial scatter (1.4826 x the median absolute deviation) in quadrature, which noise adds to it."""
    med, mad = float(np.median(r)), _mad(r)
    return float(np.sqrt(max(med * med - mad * mad, 0.0)))


def _extent(phi: np.ndarray) -> tuple[float, np.ndarray]:
    """Angles unwrapped from their widest circular gap (the opening), and their quantile-rule extent."""
    order = np.sort(phi)
    gaps = np.diff(np.concatenate([order, order[:1] + 2 * np.pi]))
    k = int(np.argmax(gaps))
    start = order[(k + 1) % len(order)]
    u = np.mod(phi - start, 2 * np.pi)
    q10, q30, q70, q90 = partition_quantile(u, _QUANTILES)
    lo, hi = edges_from_quantiles(q10, q30, q70, q90)
    return float(min(hi - lo, 2 * np.pi)), u


def section_arcs(
    points: np.ndarray,
    s: np.ndarray,
    t: np.ndarray,
    frame: LeafFrame,
    *,
    noise: float = 0.0,
    per_band: int = SECTION_POINTS_PER_BAND,
) -> SectionArcs:
    """The section's angular extent, arc length and ``t`` width in bands along the midrib.

    Parameters
    ----------
    points : (n, 3) ndarray of float, metres
        The leaf's (inlier) points.
    s, t : (n,) ndarray of float, metres
        Their leaf coordinates on ``frame``.
    frame : LeafFrame
    noise : float, metres
        The leaf's normal noise sigma (:func:`~laiflow.geometry.leaf.blur.normal_noise`): a band's
        circle counts only with a radius of at least :data:`SECTION_RADIUS_NOISE` of it.
    per_band : int
        Points per band (between 4 and 20 bands from base to tip).

    Returns
    -------
    SectionArcs

    Examples
    --------
    A 20 cm blade 3 cm wide rolled into a closed tube (radius 4.8 mm), 1 mm noise: its section is
    measured a full turn, about 3 cm long, where the leaf frame's profile reaches two thirds of it:

    >>> from laiflow.geometry.leaf.outline import fit_once
    >>> gen = np.random.default_rng(0)
    >>> u, v = gen.random(6000) * 0.2, gen.random(6000) - 0.5
    >>> r, ang = 0.03 / (2 * np.pi), v * 2 * np.pi
    >>> pts = np.c_[r * np.sin(ang), r * (1 - np.cos(ang)), u] + gen.normal(0, 0.001, (6000, 3))
    >>> fit = fit_once(pts, rng=0)
    >>> lc = fit.coords
    >>> sec = section_arcs(pts[lc.inlier], lc.s[lc.inlier], lc.t[lc.inlier], fit.frame)
    >>> round(float(np.median(sec.extent) / np.pi), 1), round(float(np.median(sec.arc)), 2)
    (1.9, 0.03)
    >>> bool(np.median(sec.factor) > 1.2)
    True
    """
    pts = np.asarray(points, float)
    s, t = np.asarray(s, float), np.asarray(t, float)
    n_bands = int(np.clip(len(s) // max(per_band, 1), *SECTION_BANDS))
    empty = np.zeros(0)
    if len(s) < SECTION_BANDS[0] * SECTION_MIN_POINTS:
        return SectionArcs(empty, empty, empty, empty, np.zeros(0, bool), np.zeros(0, bool))
    bounds = frame.base_s + frame.length_m * np.linspace(0.0, 1.0, n_bands + 1)
    c, _, B, N, _ = frame._frame(s)
    rel = pts - c
    b, n = np.sum(rel * B, axis=1), np.sum(rel * N, axis=1)
    band = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, n_bands - 1)
    centres = 0.5 * (bounds[1:] + bounds[:-1])
    rel_c = (centres - frame.base_s) / max(frame.length_m, 1e-12)
    span = (rel_c >= SECTION_SPAN[0]) & (rel_c <= SECTION_SPAN[1])
    ratio = _spread_ratio(b, n, band, n_bands)
    cand = span & np.isfinite(ratio)
    if not cand.any() or float(np.median(ratio[cand])) < HALF_TURN_SPREAD:
        zero, none = np.zeros(n_bands), np.full(n_bands, np.nan)
        return SectionArcs(centres, zero, none, none, span, np.zeros(n_bands, bool))
    cs, ext, arc, wid = (np.full(n_bands, np.nan) for _ in range(4))
    res = np.zeros(n_bands, bool)
    for i in range(n_bands):
        sel = band == i
        if int(sel.sum()) < SECTION_MIN_POINTS:
            continue
        cs[i] = float(np.mean(s[sel]))
        q10, q30, q70, q90 = partition_quantile(t[sel], _QUANTILES)
        lo, hi = edges_from_quantiles(q10, q30, q70, q90)
        wid[i] = hi - lo
        centre = _circle(b[sel], n[sel])
        if centre is None:
            ext[i] = 0.0
            continue
        db, dn = b[sel] - centre[0], n[sel] - centre[1]
        r = np.hypot(db, dn)
        rho = _radius(r)
        ext[i], _ = _extent(np.arctan2(dn, db))
        arc[i] = ext[i] * rho
        # a circle that explains the section no better than a line does, or one within the noise: flat
        res[i] = _mad(_off_line(b[sel], n[sel])) ** 2 >= SECTION_RESOLVED * _mad(r) ** 2
        res[i] &= rho >= SECTION_RADIUS_NOISE * noise
    ok = np.isfinite(cs)
    rel_s = (cs[ok] - frame.base_s) / max(frame.length_m, 1e-12)
    middle = (rel_s >= SECTION_SPAN[0]) & (rel_s <= SECTION_SPAN[1])
    return SectionArcs(cs[ok], ext[ok], arc[ok], wid[ok], middle, res[ok])
