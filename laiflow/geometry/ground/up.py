"""The up direction of a maize cloud from its shape, for a cloud given without ``--up``.

With soil, up is the soil plane's normal towards the plants (:func:`~laiflow.geometry.ground.plane.fit_ground_plane`).
Without soil (a plant-only cloud, a scan cropped above the soil), :func:`estimate_up` takes the
axis along which a stem column rises furthest over the cloud's extent along it
(:func:`~laiflow.geometry.plants.stems.find_stems`, searched along the cloud's three principal axes,
then once more along the columns' own mean axis),
and its sign from where the plant's points are: a maize plant holds more of its points in the upper
half of its height (the leaves) than in the lower half (the bare stem and the lowest leaves).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from laiflow.geometry._core.checks import as_points

__all__ = ["UpEstimate", "estimate_up"]

logger = logging.getLogger(__name__)

#: Points the estimate is measured on (a random sample): 10 000. The stem search costs ~0.1 s per
#: direction on it; the axis and sign errors on the tune scenes (exp1-exp6 seeds 0-4, exp1 seeds
#: 5-14, tilts up to 180 deg, soil cut away by the labels) did not change against 20 000.
UP_SAMPLE = 10_000
#: Widest stem section searched, relative to the cloud's extent along the direction tried: 0.04
#: (a 2-4 cm stem of a 0.5-1 m plant). Chosen on the tune scenes above (40 plant-only clouds):
#: median error 5.1 deg, 11 over 30 deg; 0.08 (the former estimate of
#: benchmarks/segmentation_real.py) gave 16 deg on a subset, 0.02-0.03 14-64 deg (stems missed).
UP_STEM_DIAMETER_SHARE = 0.04
#: Shortest stem column, relative to the same extent: 0.1 (same tune scenes; 0.15 gave a median of
#: 6.2 deg and 12 over 30, 0.05 let edge-on leaf strips win: 54 deg on a subset).
UP_STEM_LENGTH_SHARE = 0.1
#: Stems are searched in this lower share of the extent: 0.5 (a foot hidden by the lowest leaves shows
#: within the lower half; the share of :data:`~laiflow.geometry.ground.foot.FOOT_SEARCH_SHARE`).
UP_SEARCH_SHARE = 0.5
#: The sign is sure when the median height along the axis is at least this far from the middle of
#: the extent, as a share of the extent: 0.03. On the tune scenes above the median sat 0.04-0.15
#: above the middle along the true up (every scene right); below 0.03 a cloud is as heavy at both ends.
UP_SIGN_MARGIN = 0.03


@dataclass(frozen=True)
class UpEstimate:
    """An up direction estimated from the cloud.

    Attributes
    ----------
    up : (3,) ndarray of float
        Unit up direction, input axes.
    method : str
        ``"stem column"`` (the stem columns' axis) or ``"principal axis"`` (no column found: the
        cloud's principal axis of the largest spread ... see :func:`estimate_up`).
    confidence : str
        ``"sure"`` or ``"unsure"``.
    reason : str
        One line: what the estimate rests on.
    """

    up: np.ndarray
    method: str
    confidence: str
    reason: str


def _column_rise(pts: np.ndarray, u: np.ndarray, spacing: float) -> tuple[float, np.ndarray | None]:
    """Rise of the longest stem column standing along `u` over the extent along it, and the columns' mean axis."""
    from laiflow.geometry.plants.stems import find_stems

    h = pts @ u
    h0, span = float(h.min()), float(np.ptp(h))
    if not span > 0:
        return 0.0, None
    stems = find_stems(
        pts,
        up=u,
        offset=-h0,
        spacing=spacing,
        max_diameter=UP_STEM_DIAMETER_SHARE * span,
        min_length=UP_STEM_LENGTH_SHARE * span,
        search_height=UP_SEARCH_SHARE * span,
    )
    total, axis = 0.0, np.zeros(3)
    for s in stems:
        rise = float(s.height - (s.foot @ u - h0))
        if rise > 0:
            total = max(total, rise / span)
            axis += rise * np.asarray(s.axis, float)
    n = float(np.linalg.norm(axis))
    return total, (axis / n if n > 0 else None)


def estimate_up(points: np.ndarray, *, spacing: float, rng: np.random.Generator | int | None = 0) -> UpEstimate:
    """Estimate the up direction of a cloud of maize plants from its shape alone.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
        The cloud (plants, with or without soil and strays).
    spacing : float
        Measured point spacing of `points` (unit of `points`).
    rng : numpy.random.Generator or int or None
        Seeds the sample the estimate is measured on.

    Returns
    -------
    UpEstimate
        The axis: along each principal axis of the cloud, both ways, stem columns are searched
        (widths relative to the extent along it, :data:`UP_STEM_DIAMETER_SHARE`,
        :data:`UP_STEM_LENGTH_SHARE`); the direction whose columns rise most wins, refined to their
        mean axis and searched once more along it (the longest column over the extent along its
        direction decides). Without any column, the principal axis the
        columns would have been searched along first (the middle one of a single plant's fan of
        leaves is up more often than not: ``confidence`` is then ``"unsure"``). The sign: the half
        of the extent along the axis holding more points is the top; ``"unsure"`` when the median
        height is within :data:`UP_SIGN_MARGIN` of the middle.
    """
    pts = as_points(points)
    if len(pts) < 20 or not (np.isfinite(spacing) and spacing > 0):
        raise ValueError("estimate_up needs at least 20 points and a positive spacing")
    gen = np.random.default_rng(rng)
    if len(pts) > UP_SAMPLE:
        keep = gen.choice(len(pts), UP_SAMPLE, replace=False)
        spacing = spacing * np.sqrt(len(pts) / UP_SAMPLE)  # a surface sample: spacing grows as 1/sqrt(density)
        pts = pts[keep]
    pts = pts - pts.mean(axis=0)
    axes = np.linalg.svd(pts, full_matrices=False)[2]
    best_rise, best_axis = 0.0, None
    for a in axes:
        for u in (a, -a):
            rise, axis = _column_rise(pts, u, spacing)
            if rise > best_rise and axis is not None:
                best_rise, best_axis = rise, axis
    if best_axis is not None:
        rise, axis = _column_rise(pts, best_axis, spacing)
        if rise >= best_rise and axis is not None:
            best_rise, best_axis = rise, axis
        u, method = best_axis, "stem column"
        why = f"a stem column rising {best_rise:.2f} of the extent along it"
    else:
        u, method = axes[1], "principal axis"
        why = "no stem column along any principal axis: the middle principal axis"
    h = pts @ u
    lo, span = float(h.min()), float(np.ptp(h))
    if not span > 0:  # the points are flat along every axis tried (a line, a sheet seen edge-on)
        raise ValueError("the points have no extent along the axis found: no up can be read from their shape")
    skew = float(np.median(h) - lo) / span - 0.5
    if skew < 0:
        u, skew = -u, -skew
    # Sure when a stem column stands on the chosen bottom: on the tune scenes above the 16 sure estimates
    # (of 40) were all within 29 deg (median 3.0); a column standing only the other way (a leaf strip, or
    # the heavier half at the foot) came with 7 of the 11 errors over 30 deg, every one of which is unsure.
    standing = _column_rise(pts, u, spacing)[0] if method == "stem column" else 0.0
    sure = standing > 0 and skew >= UP_SIGN_MARGIN
    reason = f"{why}; its upper half holds more points (median {0.5 + skew:.2f} of the extent up)" + (
        "" if standing > 0 else "; no stem column stands on that bottom"
    )
    logger.debug("estimate_up: %s -> %s (%s)", reason, np.round(u, 4), "sure" if sure else "unsure")
    return UpEstimate(np.asarray(u, float), method, "sure" if sure else "unsure", reason)
