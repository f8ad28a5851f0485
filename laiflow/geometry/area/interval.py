"""An interval for each leaf's area from split-half resampling (beyond the paper).

The leaf's points are split at random into two halves and the estimator measures each
half as it measured the whole leaf. Two things the estimator cannot know are read from
the three areas ``A`` (all points), ``a`` and ``b`` (the halves):

* the sampling spread: ``(a - b) / 2A`` (how much the answer depends on which points
  happened to be sampled; for noise averaging as ``1/n`` the full leaf's own spread is of
  this order);
* the density sensitivity: ``((a + b)/2 - A) / A`` (how much halving the density moves
  the answer; an estimator biased by sparseness or thickness moves with density).

Their root sum of squares, times :data:`SPLIT_HALF_SCALE`, is the relative standard error
``sigma``; the interval at level ``p`` is ``A (1 -/+ z sigma)`` with ``z`` the normal
quantile of ``(1 + p) / 2``, widened by :data:`FLAGGED_FACTOR` for a leaf flagged
``partial`` or ``occluded`` (holes leave part of its outline unobserved).

What it cannot see: an error the halves share (a bias that does not change with density,
such as a mesh over both faces of a thick leaf, or a leaf cut in two by segmentation).
Its coverage is measured on every scene family in ``docs/accuracy.md``.

>>> import numpy as np
>>> lo, hi = leaf_area_interval(0.02, relative_sigma(0.02, 0.0199, 0.0203), level=0.8)
>>> bool(lo < 0.02 < hi)
True
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

__all__ = ["FLAGGED_FACTOR", "SPLIT_HALF_SCALE", "leaf_area_interval", "relative_sigma", "split_halves"]

#: Scale of the split-half spread to the full leaf's standard error (-). Chosen on the tune
#: family only (perfect labels, exp1-6 seed 0, 189 leaves, area.som of the default flow): the
#: nominal 80 % interval covered 79.4 % of the leaves in the calibration run (0.7: 76.2 %,
#: 1.0: 88.4 %), 78.3 % in the stage (another random split), 82.5 % once WIDE_WINDOWS became 2
#: (docs/accuracy.md, which gives the coverage on every family; not re-chosen since).
SPLIT_HALF_SCALE = 0.8
#: Widening of a ``partial`` or ``occluded`` leaf's interval (-). Not tuned: the tune family's
#: truth-labelled leaves carry no such flag; 2 says "the unobserved outline may hold as much
#: error again as the observed part".
FLAGGED_FACTOR = 2.0


def split_halves(n: int, *, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of two random halves of ``n`` points (sizes differ by at most one)."""
    order = rng.permutation(int(n))
    return np.sort(order[: n // 2]), np.sort(order[n // 2 :])


def relative_sigma(area: float, half_a: float, half_b: float, *, scale: float = SPLIT_HALF_SCALE) -> float:
    """Relative standard error of ``area`` from the areas of its two halves (see the module).

    Returns NaN when ``area`` is not positive or a half could not be measured (NaN).
    """
    if not (area > 0) or not np.isfinite(half_a) or not np.isfinite(half_b):
        return float("nan")
    spread = (half_a - half_b) / (2.0 * area)
    density = (0.5 * (half_a + half_b) - area) / area
    return float(scale * np.hypot(spread, density))


def leaf_area_interval(area: float, sigma: float, *, level: float, flagged: bool = False) -> tuple[float, float]:
    """``(lo, hi)`` of ``area`` at ``level`` (0-1) for relative standard error ``sigma``; lo is at least 0."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if not np.isfinite(sigma):
        return float("nan"), float("nan")
    z = float(norm.ppf(0.5 * (1.0 + level)))
    half = z * sigma * (FLAGGED_FACTOR if flagged else 1.0)
    return float(area * max(0.0, 1.0 - half)), float(area * (1.0 + half))
