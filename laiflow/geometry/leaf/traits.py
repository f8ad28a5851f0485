"""Leaf traits: length, maximum width, base inclination, and the allometric area.

All measured in the leaf's own frame (:mod:`laiflow.geometry.leaf.fit`):

* ``length_m``: arc length of the blade's mid-line (the midrib on the smooth
  mid-surface, ``t = 0``) from the robust base to the robust tip;
* ``max_width_m``: the largest margin-to-margin width measured along the
  surface: the outline of the unrolled leaf
  (:func:`laiflow.geometry.leaf.outline.leaf_outline`, pushed out by its boundary
  gap) cut every half spacing along the midrib; the top of a parabola
  fitted to the cuts of the widest stretch (where the profile, smoothed
  over a quarter width, stays above 90 % of its maximum) is the maximum
  width (the maximum of a noisy profile would be biased up);
* ``inclination_deg``: angle between ``up`` and the chord of the first
  :data:`BASE_FRACTION` of the midrib (0 = upright, 90 = horizontal), the
  usual leaf-angle trait of maize.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from laiflow.errors import UsageError
from laiflow.geometry._core.checks import as_points, check_up
from laiflow.geometry.leaf.outline import LeafFit, fit_once, outline_edges

__all__ = ["BASE_FRACTION", "LeafTraits", "allometric_area", "leaf_traits"]

logger = logging.getLogger(__name__)

#: Share of the midrib, from the base, whose chord defines the inclination.
BASE_FRACTION = 0.12


@dataclass(frozen=True)
class LeafTraits:
    """Traits of one leaf.

    Attributes
    ----------
    length_m : float
        Midrib length from base to tip along the surface, metres.
    max_width_m : float
        Largest width across, along the surface, metres.
    inclination_deg : float
        Angle of the leaf base from the vertical, degrees.
    n_points : int
        Points of the leaf (all rows given).
    width_s_m, width_m : (M,) ndarray of float
        The smoothed width profile: position along the midrib and width.
    coverage : float
        Share of the leaf's outline area that has points: 1 minus the
        enclosed gaps of the flattened outline (holes, occluded patches inside
        the blade) over the outline area. Occlusion that cuts the outline
        itself is not seen.
    """

    length_m: float
    max_width_m: float
    inclination_deg: float
    n_points: int
    width_s_m: np.ndarray
    width_m: np.ndarray
    coverage: float = 1.0


def leaf_traits(
    points: np.ndarray,
    *,
    midrib: np.ndarray | None = None,
    up: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 1.0),
    rng: np.random.Generator | int | None = 0,
    fit: LeafFit | None = None,
) -> LeafTraits:
    """Length, maximum width and base inclination of one leaf.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        The leaf's points (thickness noise and floaters allowed).
    midrib : (M, 3) ndarray of float, optional
        Midrib polyline from the segmentation, base first (fixes which end
        is the base; otherwise the broader end is).
    up : (3,) array_like of float
        Upward direction (the soil plane normal).
    rng : numpy.random.Generator or int or None
        Seeds the leaf frame.
    fit : LeafFit, optional
        The leaf's frame fitted before (:func:`~laiflow.geometry.leaf.outline.fit_once`;
        ``midrib`` and ``rng`` are then not used).

    Returns
    -------
    LeafTraits

    Examples
    --------
    A 50 x 8 cm blade lying nearly flat:

    >>> gen = np.random.default_rng(0)
    >>> u = gen.random((3000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    >>> leaf = np.c_[u, 0.1 * u[:, 0] ** 2]
    >>> t = leaf_traits(leaf, rng=0)
    >>> round(t.length_m, 2), round(t.max_width_m, 2), round(t.inclination_deg)
    (0.5, 0.08, 90)
    """
    pts = as_points(points)
    up_v = check_up(np.asarray(up, dtype=float))
    fit = fit_once(pts, midrib=midrib, rng=rng) if fit is None else fit.check(len(pts))
    fr = fit.frame
    s_mid = np.linspace(fr.base_s, fr.tip_s, 256)
    line = fr.to_world(s_mid, np.zeros_like(s_mid))
    k = max(round(BASE_FRACTION * (len(s_mid) - 1)), 1)
    chord = line[k] - line[0]
    incl = float(np.degrees(np.arccos(np.clip(chord @ up_v / max(np.linalg.norm(chord), 1e-300), -1, 1))))
    ol = fit.outline()
    step = 0.5 * fr.spacing_m
    sq = np.arange(fr.base_s + step, fr.tip_s, step)
    if sq.size == 0:
        raise UsageError("the leaf is shorter than its point spacing; pass a denser leaf")
    left, right = outline_edges(ol, sq)
    ok = np.isfinite(left) & np.isfinite(right)
    # width along the surface: arc length of the profile is t itself
    raw = np.where(ok, right - left, 0.0)
    smooth = moving_mean(raw, ok, max(round(0.25 * raw.max() / step), 1))
    width = _peak(raw, ok, smooth, sq)
    length = float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
    logger.debug("leaf traits: L %.4g m, W %.4g m, inclination %.1f deg", length, width, incl)
    cover = float(np.clip(1.0 - ol.filled_m2 / ol.area_m2, 0.0, 1.0)) if ol.area_m2 > 0 else 0.0
    return LeafTraits(length, width, incl, len(pts), sq, smooth, cover)


def moving_mean(x: np.ndarray, ok: np.ndarray, win: int) -> np.ndarray:
    """Mean of the valid samples in a centred window of ``win`` samples (0 where invalid).

    The window is at most as long as ``x`` (a piece wider than four times its length,
    e.g. two crossing leaves left together, asks for a longer one; ``np.convolve``'s
    ``"same"`` output would then take the window's length).
    """
    win = int(np.clip(win, 1, max(len(x), 1)))
    kern = np.ones(win) / win
    num = np.convolve(np.where(ok, x, 0.0), kern, mode="same")
    den = np.convolve(ok.astype(float), kern, mode="same")
    return np.where(ok, num / np.maximum(den, 1e-12), 0.0)


def _peak(raw: np.ndarray, ok: np.ndarray, smooth: np.ndarray, s: np.ndarray) -> float:
    """Top of a least-squares parabola through the raw widths of the widest stretch.

    The stretch is the run around the smoothed profile's maximum where it
    stays above 90 % of it: short on a peaked blade (where the parabola is
    exact to a few 0.1 %), the whole length of a strip (where the fit
    averages the sampling noise that would bias a raw maximum up).
    """
    top = int(np.argmax(smooth))
    high = smooth >= 0.9 * smooth[top]
    lo = top - int(np.argmin(high[top::-1])) if not high[: top + 1].all() else 0
    hi = top + int(np.argmin(high[top:])) if not high[top:].all() else len(high)
    sel = np.zeros(len(raw), bool)
    sel[lo:hi] = True
    sel &= ok
    if sel.sum() < 5:
        return float(smooth[top])
    x, y = s[sel] - s[top], raw[sel]
    c2, c1, c0 = np.polyfit(x, y, 2)
    if c2 < 0 and x.min() <= -c1 / (2 * c2) <= x.max():
        return float(c0 - c1 * c1 / (4 * c2))
    return float(y.mean())  # flat (or dished) top: its mean width


def allometric_area(
    length_m: float | np.ndarray, max_width_m: float | np.ndarray, k: float = 0.75
) -> float | np.ndarray:
    """The manual leaf-area formula ``L x W x k`` (Zermas et al. 2017, Section IV-A).

    Parameters
    ----------
    length_m, max_width_m : float or ndarray of float
        Leaf length (stem to tip) and maximum width, metres.
    k : float
        Shape factor (0.75 for maize [1]_, the paper's ref. [30]).

    Returns
    -------
    float or ndarray of float
        Area, square metres (an array when either input is one).

    References
    ----------
    .. [1] E. G. Montgomery, "Correlation studies in corn," *Annual Report of the Nebraska
       Agricultural Experiment Station*, vol. 24, pp. 108-159, 1911.

    Examples
    --------
    >>> round(allometric_area(0.8, 0.1), 6)
    0.06
    """
    if not k > 0:
        raise UsageError(f"allometric factor k must be positive, got {k}; maize uses 0.75")
    area = np.asarray(length_m, dtype=float) * np.asarray(max_width_m, dtype=float) * float(k)
    return area if area.ndim else float(area)
