"""Deterministic voxel thinning to a point budget, and carrying results back to every point.

The skeleton and the plant graph do not need every point of a dense cloud: the
geometry they recover (level sets a few spacings wide, geodesics along the
surface) is the same on one point per small voxel. :func:`thin_to_budget`
picks the voxel edge that leaves at most ``max_points`` occupied voxels and
keeps, in each, the input point closest to the voxel's centroid;
:func:`nearest_kept` then gives every input point its nearest kept point, so
per-point results of the thinned cloud can be carried back row for row.

Clouds already within the budget are returned whole (the identity thinning),
so small and sparse clouds are processed exactly as before; denser clouds are
processed at the density of the budget, which makes the results of a scene
nearly independent of how densely it was sampled.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points
from laiflow.geometry._core.voxel import count_voxels, voxel_index

__all__ = [
    "GRAPH_POINTS",
    "Thinning",
    "available_cores",
    "nearest_kept",
    "per_plant_budget",
    "thin_to_budget",
    "workers_for",
]

logger = logging.getLogger(__name__)

#: Default point budget per plant of the neighbourhood graphs built on a thinned cloud: the
#: skeleton's per plant of a cluster and the plant graph's per stem of the scene
#: (:func:`per_plant_budget`; a leaf's own budget is ``leaf.working_set.LEAF_POINTS``).
GRAPH_POINTS = 150_000

#: Below this many queries a KD-tree query is faster on one thread than on all.
_PARALLEL_FROM = 20000


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def workers_for(n: int) -> int:
    """``workers`` for a cKDTree query of ``n`` points: 1 below 20 000 (thread start-up dominates), else all cores."""
    return 1 if n < _PARALLEL_FROM else -1


@dataclass(frozen=True)
class Thinning:
    """Which input points were kept, and the kept point standing for every input point.

    Attributes
    ----------
    keep : (M,) ndarray of int64
        Input rows kept, ascending. ``arange(N)`` when nothing was thinned.
    nearest : (N,) ndarray of int64
        For every input row, the position in ``keep`` of its nearest kept point
        (``nearest[keep] == arange(M)``).
    voxel_size : float
        Voxel edge used, units of the points (0.0 when nothing was thinned).
    """

    keep: np.ndarray
    nearest: np.ndarray
    voxel_size: float

    @property
    def thinned(self) -> bool:
        """True when some points were dropped."""
        return len(self.keep) < len(self.nearest)


def _occupied(points: np.ndarray, size: float) -> int:
    return count_voxels(points, voxel_size=size)


def per_plant_budget(budget: int | None, plants: int) -> int | None:
    """A graph's point budget over ``plants`` plants (at least one): ``budget`` holds per plant.

    A row whose leaves interlock is one cluster of tens of plants, and the plant graph holds a
    whole plot: one plant's budget for all of them thinned a 200-plant plot to a few thousand
    points a plant, where leaves merge (docs/method.md, Plants at field scale).

    >>> per_plant_budget(150_000, 3), per_plant_budget(150_000, 0), per_plant_budget(None, 5)
    (450000, 150000, None)
    """
    return None if budget is None else int(budget) * max(1, int(plants))


def thin_to_budget(points: np.ndarray, *, max_points: int | None, spacing: float) -> Thinning:
    """Keep at most ``max_points`` points, one per cubic voxel, the voxel as small as that allows.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
        Not modified.
    max_points : int or None
        Point budget; None (or N <= budget) keeps every point.
    spacing : float
        Measured point spacing (median nearest-neighbour distance), units of
        ``points``: the first voxel edge tried is ``spacing * sqrt(N / max_points)``
        (the edge that leaves ``max_points`` voxels on an evenly sampled surface).

    Returns
    -------
    Thinning
        ``keep`` (M,) with M <= ``max_points``, ``nearest`` (N,), ``voxel_size``.

    Notes
    -----
    Deterministic and invariant to translations and to the order of the rows
    (up to rounding): the grid starts at the points' minimum corner, each voxel
    keeps the point nearest its centre (ties: the lower row). The edge is
    grown by the square root of the excess (surfaces fill voxels in proportion
    to their area) until the budget holds; it never shrinks below ``spacing``.

    Examples
    --------
    A 10 x 10 grid of 1 cm steps thinned to at most 30 points:

    >>> x, y = np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01)
    >>> th = thin_to_budget(np.c_[x.ravel(), y.ravel(), np.zeros(100)], max_points=30, spacing=0.01)
    >>> len(th.keep), th.thinned, len(th.nearest)
    (25, True, 100)
    """
    pts = as_points(points)
    n = len(pts)
    if max_points is not None and max_points < 1:
        raise ValueError(f"max_points must be >= 1, got {max_points}")
    if max_points is None or n <= max_points:
        ident = np.arange(n, dtype=np.int64)
        return Thinning(keep=ident, nearest=ident.copy(), voxel_size=0.0)
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be positive, got {spacing}; measure it first (median NN distance)")
    size = float(spacing) * max(1.0, np.sqrt(n / max_points))
    count = _occupied(pts, size)
    slope = -2.0  # d log(count) / d log(size) of a surface; refined from the last two grids
    for _ in range(30):
        if count <= max_points:
            break
        grow = max(1.02, (0.99 * max_points / count) ** (1.0 / slope))
        new_count = _occupied(pts, size * grow)
        if new_count < count:
            slope = float(np.clip(np.log(new_count / count) / np.log(grow), -3.0, -0.5))
        size, count = size * grow, new_count
    inverse, _ = voxel_index(pts, voxel_size=size)
    # the point nearest its voxel's centre (a near-regular sample; unlike the nearest to
    # the centroid, no exact ties in two-point voxels for rounding to break either way)
    frac = (pts - pts.min(axis=0)) / size
    d2 = ((frac - np.floor(frac) - 0.5) ** 2).sum(axis=1)
    order = np.lexsort((np.arange(n), d2, inverse))
    first = np.r_[True, inverse[order][1:] != inverse[order][:-1]]
    keep = np.sort(order[first]).astype(np.int64)
    nearest = nearest_kept(pts, keep, order=order)
    logger.debug("thinned %d -> %d points (voxel %.4g = %.2f spacings)", n, len(keep), size, size / spacing)
    return Thinning(keep=keep, nearest=nearest, voxel_size=size)


def nearest_kept(points: np.ndarray, keep: np.ndarray, *, order: np.ndarray | None = None) -> np.ndarray:
    """Position in ``keep`` of the kept point nearest to every point.

    Parameters
    ----------
    points : (N, 3) ndarray of float
    keep : (M,) ndarray of int
        Rows of ``points`` kept (M >= 1).
    order : (N,) ndarray of int, optional
        A spatially coherent order to query in (e.g. points sorted by voxel);
        queries of neighbouring points in a row reuse the same tree nodes from
        cache. Default: the order of a KD-tree over the kept points' voxels
        is not known, so the rows are queried as sorted along a coarse grid.

    Returns
    -------
    (N,) ndarray of int64
        ``nearest[keep] == arange(M)``; ties go to the lower kept row.
    """
    pts = as_points(points)
    kept = np.asarray(keep, dtype=np.int64).reshape(-1)
    n = len(pts)
    tree = cKDTree(pts[kept])
    if order is None:
        order = _coherent_order(pts)
    _, j = tree.query(pts[order], k=1, workers=workers_for(n))
    out = np.empty(n, dtype=np.int64)
    out[order] = j
    out[kept] = np.arange(len(kept))  # a kept point stands for itself (duplicates included)
    return out


def _coherent_order(pts: np.ndarray) -> np.ndarray:
    """Rows sorted by a grid of about 64 points per cell (a cheap locality order)."""
    if len(pts) < 2:
        return np.arange(len(pts))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ext = np.maximum(hi - lo, 1e-300)
    cells = max(1.0, (len(pts) / 64.0) ** (1.0 / 3.0))
    ijk = np.minimum(((pts - lo) / ext * cells).astype(np.int64), int(cells))
    d = int(cells) + 1
    return np.argsort((ijk[:, 0] * d + ijk[:, 1]) * d + ijk[:, 2], kind="stable")
