"""Outlier tests on point clouds (statistical and radius), as in PCL and Open3D.

The paper combines its Euclidean clusters with PCL's statistical outlier removal
(Zermas et al. 2017, Section III-B, its [26]), the filter of Rusu et al. (2008); the
radius test is PCL's ``RadiusOutlierRemoval`` (Rusu & Cousins 2011).


The statistical test flags the same points as Open3D's ``remove_statistical_outlier``
(its ``nb_neighbors`` counting the point itself) 2.1-2.7x faster on a 193 000-point
scene (``benchmarks/library_choices.py``).

References
----------
.. [1] R. B. Rusu, Z. C. Marton, N. Blodow, M. Dolha and M. Beetz, "Towards 3D point cloud
   based object maps for household environments," *Robotics and Autonomous Systems*,
   vol. 56, no. 11, pp. 927-941, 2008.
.. [2] R. B. Rusu and S. Cousins, "3D is here: Point Cloud Library (PCL)," in *Proc. IEEE
   Int. Conf. Robotics and Automation (ICRA)*, 2011, pp. 1-4.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points
from laiflow.geometry._core.spacing import count_own_neighbors

__all__ = ["radius_outliers", "statistical_outliers"]

logger = logging.getLogger(__name__)


def statistical_outliers(points: np.ndarray, *, k: int = 16, std_ratio: float = 2.0) -> np.ndarray:
    """Flag points whose mean distance to their neighbours is unusually large.

    For each point the mean distance to its `k` nearest neighbours (the point
    itself excluded, as PCL's ``StatisticalOutlierRemoval``) is computed; a
    point is an outlier when that mean exceeds ``mu + std_ratio * sigma``,
    with ``mu`` and ``sigma`` the mean and sample standard deviation of those
    means over the whole cloud.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    k : int
        Number of neighbours (clipped to N - 1).
    std_ratio : float
        Threshold in standard deviations; larger keeps more points.

    Returns
    -------
    (N,) ndarray of bool
        True for outliers. All False when N < 3.

    Examples
    --------
    A 10 x 10 grid of 1 cm steps and one point 20 cm above it:

    >>> x, y = np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01)
    >>> cloud = np.vstack([np.c_[x.ravel(), y.ravel(), np.zeros(100)], [[0.05, 0.05, 0.2]]])
    >>> np.flatnonzero(statistical_outliers(cloud, k=8)).tolist()
    [100]
    """
    pts = as_points(points)
    n = len(pts)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    kk = min(int(k), n - 1)
    if kk < 1 or n < 3:
        return np.zeros(n, dtype=bool)
    # As query_own_points (queried in the tree's leaf order), but on a sliding-midpoint tree
    # (builds faster than the median split, same answers) and scattering back only the (N,)
    # means, not the (N, k + 1) rows (timed in docs/method.md, Outliers).
    tree = cKDTree(pts, balanced_tree=False)
    order = tree.indices
    d, _ = tree.query(tree.data[order], k=kk + 1, workers=-1)
    mean_d = np.empty(n)
    mean_d[order] = (d.sum(axis=1) - d[:, 0]) / kk  # d[:, 0]: the point itself (0)
    mu = mean_d.mean()
    sigma = mean_d.std(ddof=1)
    out = mean_d > mu + std_ratio * sigma
    logger.debug("statistical outliers: %d of %d (k=%d, std_ratio=%g)", out.sum(), n, kk, std_ratio)
    return out


def radius_outliers(points: np.ndarray, *, radius: float, min_neighbors: int) -> np.ndarray:
    """Flag points with fewer than `min_neighbors` other points within `radius`.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    radius : float
        Search radius, in the units of `points` (the sphere is closed).
    min_neighbors : int
        Neighbours needed to be kept, the point itself not counted.

    Returns
    -------
    (N,) ndarray of bool
        True for outliers.

    Examples
    --------
    >>> x, y = np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01)
    >>> cloud = np.vstack([np.c_[x.ravel(), y.ravel(), np.zeros(100)], [[0.05, 0.05, 0.2]]])
    >>> np.flatnonzero(radius_outliers(cloud, radius=0.015, min_neighbors=2)).tolist()
    [100]
    """
    pts = as_points(points)
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    counts = count_own_neighbors(cKDTree(pts), r=radius)
    out = (np.asarray(counts) - 1) < min_neighbors
    logger.debug("radius outliers: %d of %d (r=%g, min=%d)", out.sum(), len(pts), radius, min_neighbors)
    return out
