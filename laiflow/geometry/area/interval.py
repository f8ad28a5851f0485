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

What the halves cannot see: an error they share (a bias that does not change with density,
such as a mesh over both faces of a thick leaf, or a leaf cut in two by segmentation). For
the segmentation's share, a third term: the leaf's **contact share** ``q``, the share of its
points with a point of another leaf or of the stem among their nearest neighbours
(:func:`contact_shares`). A leaf segmented in the open has only its base in contact; one cut
at a crossing, or merged with a neighbour, has a long seam. ``q`` times
:data:`CONTACT_SCALE` is added in quadrature to ``sigma`` (``laiflow`` flow; the ``measure``
flow takes its given labels as exact: scale 0). Its coverage is measured on every scene
family in ``docs/accuracy.md``.

>>> import numpy as np
>>> lo, hi = leaf_area_interval(0.02, relative_sigma(0.02, 0.0199, 0.0203), level=0.8)
>>> bool(lo < 0.02 < hi)
True
"""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from laiflow.geometry._core.thinning import workers_for

__all__ = [
    "CONTACT_NEIGHBOURS",
    "CONTACT_SCALE",
    "FLAGGED_FACTOR",
    "SPLIT_HALF_SCALE",
    "contact_shares",
    "leaf_area_interval",
    "relative_sigma",
    "split_halves",
]

#: Scale of the split-half spread to the full leaf's standard error (-). Chosen on the tune
#: family only (perfect labels, exp1-6 seed 0, 189 leaves, area.leaf_surface of the default
#: flow; ``benchmarks/interval_calibration.py tune --perfect``): re-chosen after the blur
#: deconvolution (which had brought 0.8 down to 77.2 %): the smallest scale whose nominal 80 %
#: interval covers at least 80 % of the leaves, 1.0: 81.5 % (0.8: 77.2 %, 0.9: 78.8 %, 1.1:
#: 84.1 %, 1.2: 87.3 %). docs/accuracy.md gives the coverage on every family.
SPLIT_HALF_SCALE = 1.0
#: Widening of a ``partial`` or ``occluded`` leaf's interval (-). Not tuned: the tune family's
#: truth-labelled leaves carry no such flag; 2 says "the unobserved outline may hold as much
#: error again as the observed part".
FLAGGED_FACTOR = 2.0
#: Relative standard error of a leaf's area per unit of its contact share (-). Chosen on the
#: tune family only, in the full flow (exp1-6 seed 0, 171 leaves matched at IoU >= 0.5): the
#: nominal 80 % interval covered 52.6 % of them with the split halves alone (SPLIT_HALF_SCALE
#: 1.0), 78.4 % with 5, 80.1 % with 5.5, 80.7 % with 6: the smallest at or above 80 % (script
#: and figures in docs/method.md, Leaf-area intervals). Spearman correlation of a leaf's
#: |error| with its contact share on those leaves: 0.55.
CONTACT_SCALE = 5.5
#: Neighbours of a point searched for another label (the point itself excluded), within
#: ``touch`` (3 point spacings in the stage): 8, the ring of a point on a sampled surface. Not tuned.
CONTACT_NEIGHBOURS = 8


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


def contact_shares(points: np.ndarray, labels: np.ndarray, *, touch: float) -> dict[int, float]:
    """Share of each leaf's points that have a point of another label among their nearest neighbours.

    Parameters
    ----------
    points : (N, 3) float
        Metric points of the leaves and the stem.
    labels : (N,) int
        Leaf id of each point (>= 0), or any negative value for the stem.
    touch : float
        Neighbours farther than this (metres) are not searched.

    Returns
    -------
    dict of int to float
        Contact share of every leaf id in ``labels``.

    Examples
    --------
    >>> pts = np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)]
    >>> contact_shares(pts, np.array([0] * 5 + [1] * 5), touch=1.5)
    {0: 0.2, 1: 0.2}
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, float)
    labels = np.asarray(labels)
    if not len(pts):
        return {}
    k = min(CONTACT_NEIGHBOURS + 1, len(pts))
    # the query over every leaf and stem point (millions on a field plot) on all cores, as the floor's,
    # asked in the tree's leaf order (neighbouring queries walk the same nodes: cache-friendly; each
    # point's answer is its own whatever the order) and scattered back
    tree = cKDTree(pts)
    order = tree.indices
    d, j = tree.query(pts[order], k=k, distance_upper_bound=touch, workers=workers_for(len(pts)))
    d, j = d.reshape(len(pts), k), j.reshape(len(pts), k)
    found = np.isfinite(d)
    other = found & (labels[np.minimum(j, len(pts) - 1)] != labels[order][:, None])
    contact = np.empty(len(pts), dtype=bool)
    contact[order] = other.any(axis=1)
    leaf = labels >= 0
    ids, inv = np.unique(labels[leaf], return_inverse=True)
    touching = np.bincount(inv, weights=contact[leaf], minlength=len(ids))
    return {int(i): float(t / n) for i, t, n in zip(ids, touching, np.bincount(inv, minlength=len(ids)))}


def leaf_area_interval(
    area: float, sigma: float, *, level: float, flagged: bool = False, contact: float = 0.0
) -> tuple[float, float]:
    """``(lo, hi)`` of ``area`` at ``level`` (0-1) for relative standard error ``sigma``; lo is at least 0.

    ``contact`` is the segmentation's relative standard error (``CONTACT_SCALE`` times the
    leaf's contact share), added in quadrature.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if not np.isfinite(sigma):
        return float("nan"), float("nan")
    z = float(norm.ppf(0.5 * (1.0 + level)))
    half = z * float(np.hypot(sigma * (FLAGGED_FACTOR if flagged else 1.0), contact))
    return float(area * max(0.0, 1.0 - half)), float(area * (1.0 + half))
