"""Heights above the ground plane and the metric scale of a reconstruction (Eq. 8)."""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry.spacing import as_points, count_own_neighbors, point_spacing, unit_vector

__all__ = ["heights_above_plane", "reconstructed_plant_height", "scale_from_height"]

logger = logging.getLogger(__name__)

#: Candidates tested in the first batch when looking for the highest supported point (doubles after).
_BATCH = 256


def heights_above_plane(points: np.ndarray, *, normal: np.ndarray, offset: float) -> np.ndarray:
    """Signed distance of each point to the plane ``n . x + d = 0``.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    normal : (3,) ndarray of float
        Plane normal, pointing to the positive side (towards the plants for a
        :class:`~laiflow.geometry.ground.GroundFit`). Need not be unit: the
        plane is ``normal . x + offset = 0`` and the result is divided by
        ``|normal|``.
    offset : float
        The plane's ``d``.

    Returns
    -------
    (N,) ndarray of float
        Signed heights, in the units of `points`; positive on the side `normal`
        points to.
    """
    pts = as_points(points)
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    unit = unit_vector(n)
    return pts @ unit + float(offset) / float(np.linalg.norm(n))


def reconstructed_plant_height(
    points: np.ndarray,
    *,
    normal: np.ndarray,
    offset: float,
    quantile: float = 1.0,
    radius: float | None = None,
    min_neighbors: int = 4,
) -> float:
    """Robust height of the tallest plant above the soil plane.

    Points that are isolated (fewer than `min_neighbors` other points within
    `radius`: floaters, SfM specks) are ignored; the result is the `quantile`
    of the heights of the remaining points. The default ``quantile=1.0``
    returns the highest *supported* point, which is unbiased for a clean plant
    top, unlike a plain top quantile of all heights (which sits below the top
    by an amount that depends on how many points the top holds). A floater
    cluster of more than `min_neighbors` points within `radius` is treated as
    plant; remove such clusters first (e.g. with
    :func:`~laiflow.geometry.cluster.euclidean_clusters`).

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The plant points (soil may be included: it is low).
    normal, offset
        The ground plane, `normal` towards the plants.
    quantile : float in (0, 1]
        Quantile of the supported heights to return.
    radius : float, optional
        Support radius, in the units of `points`. Default: 4 x the measured
        point spacing (:func:`~laiflow.geometry.spacing.point_spacing`).
    min_neighbors : int
        Other points needed within `radius` for a point to count.

    Returns
    -------
    float
        Height, in the units of `points`.

    Raises
    ------
    ValueError
        If no point is supported or the quantile is out of range.
    """
    pts = as_points(points, min_points=1)
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {quantile}")
    h = heights_above_plane(pts, normal=normal, offset=offset)
    if min_neighbors <= 0:
        return float(np.quantile(h, quantile))
    if radius is None:
        radius = 4.0 * point_spacing(pts)
    if quantile < 1.0:
        counts = count_own_neighbors(cKDTree(pts), r=radius) - 1
        kept = h[counts >= min_neighbors]
        if kept.size == 0:
            raise ValueError(f"no point has {min_neighbors} neighbours within {radius:g}; increase radius")
        return float(np.quantile(kept, quantile))
    # Highest supported point, top down. A neighbour within `radius` of a candidate
    # is at most `radius` lower, so only the points that high are searched.
    order = np.argsort(-h, kind="stable")
    neg_h = -h[order]  # ascending
    margin = radius * (1.0 + 1e-9) + 1e-12 * float(np.abs(h).max())
    start, batch = 0, _BATCH
    while start < len(order):
        stop = min(start + batch, len(order))
        pool = int(np.searchsorted(neg_h, neg_h[stop - 1] + margin, side="right"))
        tree = cKDTree(pts[order[:pool]])
        counts = tree.query_ball_point(pts[order[start:stop]], r=radius, workers=-1, return_length=True) - 1
        ok = np.flatnonzero(counts >= min_neighbors)
        if ok.size:
            if start + ok[0]:
                logger.debug("plant height: skipped %d unsupported top points", start + ok[0])
            return float(h[order[start + ok[0]]])
        start, batch = stop, 2 * batch
    raise ValueError(f"no point has {min_neighbors} neighbours within {radius:g}; increase radius")


def scale_from_height(h_real_m: float, h_reconstructed: float) -> float:
    """Metres per input unit from a known plant height (Eq. 8: ``s = h_real / h_reconstructed``).

    Parameters
    ----------
    h_real_m : float
        Measured height of the plant, metres.
    h_reconstructed : float
        Its height in the reconstruction, input units
        (:func:`reconstructed_plant_height`).

    Returns
    -------
    float
        Scale factor s; metric coordinates are ``points * s``.

    Raises
    ------
    ValueError
        If either height is not a finite positive number.
    """
    for name, value in (("h_real_m", h_real_m), ("h_reconstructed", h_reconstructed)):
        if not (isinstance(value, (int, float, np.number)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite height > 0, got {value!r}; measure the plant again")
    return float(h_real_m) / float(h_reconstructed)
