"""Heights above the ground plane and the metric scale of a reconstruction (Eq. 8).

The paper scales its SfM reconstruction by the ratio of a plant's real to reconstructed height
(Zermas et al. 2017, Section III-C, Eq. 8); here the reconstructed height is the highest
supported point above the soil at that plant's own stem foot, as a ruler measures it.

References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points, unit_vector
from laiflow.geometry._core.spacing import count_own_neighbors, point_spacing

__all__ = [
    "cloud_soil_levels_near",
    "heights_above_plane",
    "highest_supported_index",
    "reconstructed_plant_height",
    "scale_from_height",
    "soil_height_at_foot",
    "soil_level_near",
    "soil_levels_near",
]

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
        :class:`~laiflow.geometry.ground.plane.GroundFit`). Need not be unit: the
        plane is ``normal . x + offset = 0`` and the result is divided by
        ``|normal|``.
    offset : float
        The plane's ``d``.

    Returns
    -------
    (N,) ndarray of float
        Signed heights, in the units of `points`; positive on the side `normal`
        points to.

    Examples
    --------
    >>> heights_above_plane(np.array([[0.0, 0.0, 0.5], [1.0, 2.0, 1.5]]), normal=np.array([0, 0, 2.0]), offset=-1.0)
    array([0., 1.])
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
    :func:`~laiflow.geometry.filters.clusters.euclidean_clusters`).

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
        point spacing (:func:`~laiflow.geometry._core.spacing.point_spacing`).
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

    Examples
    --------
    A column of points 1 cm apart up to 49 cm, and a floater at 90 cm:

    >>> x, y, z = np.meshgrid(np.arange(5) * 0.01, np.arange(5) * 0.01, np.arange(50) * 0.01)
    >>> plant = np.vstack([np.c_[x.ravel(), y.ravel(), z.ravel()], [[0.02, 0.02, 0.9]]])
    >>> round(reconstructed_plant_height(plant, normal=np.array([0, 0, 1.0]), offset=0.0), 6)
    0.49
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
    return float(h[highest_supported_index(pts, h, radius=radius, min_neighbors=min_neighbors)])


def highest_supported_index(points: np.ndarray, heights: np.ndarray, *, radius: float, min_neighbors: int = 4) -> int:
    """Row of the highest point with at least `min_neighbors` other points within `radius`.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    heights : (N,) ndarray of float
        Height of each point above the soil, same unit.
    radius : float
        Support radius, same unit.
    min_neighbors : int
        Other points needed within `radius`.

    Returns
    -------
    int
        Row index into `points`.

    Raises
    ------
    ValueError
        If no point is supported.
    """
    pts = as_points(points, min_points=1)
    h = np.asarray(heights, dtype=np.float64).reshape(-1)
    # Top down. A neighbour within `radius` of a candidate is at most `radius` lower,
    # so only the points that high are searched.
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
            return int(order[start + ok[0]])
        start, batch = stop, 2 * batch
    raise ValueError(f"no point has {min_neighbors} neighbours within {radius:g}; increase radius")


def soil_height_at_foot(
    points: np.ndarray,
    heights: np.ndarray,
    *,
    top: int,
    soil_points: np.ndarray,
    soil_heights: np.ndarray,
    normal: np.ndarray,
    spacing: float,
    foot_band: float = 0.08,
    soil_radius: float = 0.1,
    min_soil_points: int = 10,
) -> tuple[float, np.ndarray | None]:
    """Height of the soil, above the fitted plane, at the stem foot of the plant that holds point `top`.

    A plant's height is measured from the soil at its stem foot to its top. Real
    soil is not flat: a plant standing on a mound 1.5 cm above the mean soil plane
    would otherwise look 1.5 cm taller, which moves the scale of Eq. 8 by several
    per cent (and the areas by twice that). The foot is found by walking down
    the plant from its top: the plant points are thinned to a voxel grid, joined
    in a neighbourhood graph, and the foot is the low voxel (within
    ``foot_band * H`` of the lowest plant point, H the top's height) nearest to
    the top *along the plant* (geodesic distance), so the foot of the plant the
    top belongs to, not the nearest foot in plan. The soil height there is the
    median height of the soil points within ``soil_radius * H`` of the foot,
    measured in the soil plane.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        Plant points (soil and outliers excluded), any length unit.
    heights : (N,) ndarray of float
        Their heights above the soil plane, same unit.
    top : int
        Row of the plant's top in `points`.
    soil_points : (M, 3) ndarray of float
        Points classified as soil.
    soil_heights : (M,) ndarray of float
        Their heights above the plane (about zero, with the soil's relief).
    normal : (3,) ndarray of float
        The soil plane's normal.
    spacing : float
        Measured point spacing of `points`.
    foot_band, soil_radius : float
        Fractions of the top's height H: how high above the lowest plant point a
        foot may start, and the radius in plan of the soil patch read around it.
    min_soil_points : int
        Fewer soil points than this around the foot (soil hidden, or no soil in
        the cloud) give 0: the plane itself.

    Returns
    -------
    soil_height : float
        Soil height at the foot above the plane, units of `points`; 0.0 when it
        cannot be read (no foot reachable, too little soil around it, or a
        relief over `soil_radius` * H, which is not soil relief).
    foot : (3,) ndarray of float or None
        The foot voxel's centre, or None when no foot was found.
    """
    from laiflow.geometry._core.graph import geodesic_from, neighbourhood_graph
    from laiflow.geometry._core.voxel import voxel_downsample

    pts = as_points(points, min_points=1)
    h = np.asarray(heights, dtype=np.float64).reshape(-1)
    top_h = float(h[top])
    if not (top_h > 0 and spacing > 0):
        return 0.0, None
    # cells of H / 100 (a few thousand per plant) whatever the density: the cost does not grow with it
    cell = max(2.0 * float(spacing), top_h / 100.0)
    red = voxel_downsample(pts, voxel_size=cell)
    vh = np.bincount(red.inverse, weights=h, minlength=len(red.points)) / red.counts
    graph = neighbourhood_graph(red.points, radius=3.0 * cell, k=10)
    dist, _ = geodesic_from(graph, np.array([red.inverse[top]]), symmetric=True)
    low = np.flatnonzero((vh < float(h.min()) + foot_band * top_h) & np.isfinite(dist))
    if low.size == 0:
        return 0.0, None
    foot = red.points[low[np.argmin(dist[low])]]
    level = soil_level_near(
        foot, soil_points, soil_heights, normal=normal, radius=soil_radius * top_h, min_points=min_soil_points
    )
    return level, foot


def soil_level_near(
    at: np.ndarray,
    soil_points: np.ndarray,
    soil_heights: np.ndarray,
    *,
    normal: np.ndarray,
    radius: float,
    min_points: int = 10,
) -> float:
    """Median height above the plane of the soil points within `radius` of `at`, measured in plan.

    Parameters
    ----------
    at : (3,) ndarray of float
        Where (e.g. a stem foot or base), any length unit.
    soil_points : (M, 3) ndarray of float
    soil_heights : (M,) ndarray of float
        Their heights above the soil plane.
    normal : (3,) ndarray of float
        The soil plane's normal.
    radius : float
        Radius in plan, units of the points.
    min_points : int
        Fewer soil points than this within `radius` give 0.0 (the plane).

    Returns
    -------
    float
        The local soil level; 0.0 when too little soil is seen there or when the
        level exceeds `radius` (not soil relief).

    Examples
    --------
    Soil 1 cm above the plane around the origin, and a 6 cm ridge beyond x = 5 cm:

    >>> x, y = np.meshgrid(np.arange(-10, 11) * 0.01, np.arange(-10, 11) * 0.01)
    >>> soil = np.c_[x.ravel(), y.ravel(), 0.01 + 0.05 * (x.ravel() > 0.05)]
    >>> round(soil_level_near(np.zeros(3), soil, soil[:, 2], normal=np.array([0, 0, 1.0]), radius=0.05), 6)
    0.01
    """
    return float(
        soil_levels_near(
            np.asarray(at, dtype=np.float64).reshape(1, 3),
            soil_points,
            soil_heights,
            normal=normal,
            radius=np.array([radius]),
            min_points=min_points,
        )[0]
    )


def soil_levels_near(
    at: np.ndarray,
    soil_points: np.ndarray,
    soil_heights: np.ndarray,
    *,
    normal: np.ndarray,
    radius: np.ndarray,
    min_points: int = 10,
) -> np.ndarray:
    """:func:`soil_level_near` for many places at once (one 2-D KD-tree of the soil in plan).

    Parameters
    ----------
    at : (P, 3) ndarray of float
    soil_points, soil_heights, normal, min_points
        As :func:`soil_level_near`.
    radius : (P,) ndarray of float
        Radius in plan for each place.

    Returns
    -------
    (P,) ndarray of float
    """
    from laiflow.geometry.area.projected import plane_basis

    places = as_points(at)
    rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(places),))
    sp = as_points(soil_points)
    if len(sp) < min_points or not len(places):
        return np.zeros(len(places))
    basis = plane_basis(unit_vector(np.asarray(normal, dtype=np.float64).reshape(3)))  # (2, 3) in-plane axes
    plan = sp @ basis.T
    sh = np.asarray(soil_heights, dtype=np.float64).reshape(-1)
    at_plan = places @ basis.T
    reach = float(np.max(rad, initial=0.0))
    if np.isfinite(reach) and reach > 0 and len(places) < len(plan):
        # only soil within the largest radius of some place can count: keep that (and a little
        # more), then a tree of those alone (a field's soil is millions of points)
        near_any = _near_any(plan, at_plan, reach)
        plan, sh = plan[near_any], sh[near_any]
    return _levels(plan, sh, at_plan, rad, min_points)


def cloud_soil_levels_near(
    at: np.ndarray,
    points: np.ndarray,
    cls: np.ndarray,
    soil_class: int,
    *,
    scale: float,
    normal: np.ndarray,
    offset: float,
    radius: np.ndarray,
    min_points: int = 10,
) -> np.ndarray:
    """:func:`soil_levels_near` of the soil rows of a whole cloud, read in place.

    The same levels as ``soil_levels_near(at, points[soil] * scale, (points[soil] @ normal + offset)
    * scale, ...)`` with ``soil = cls == soil_class``, without those copies of the soil: one
    compiled pass keeps only the soil in the grid cells around the places
    (:func:`laiflow.geometry.scale.cloud_pass.soil_in_marked_cells`).

    Parameters
    ----------
    at : (P, 3) ndarray of float
        The places, metres.
    points : (N, 3) ndarray of float
        The cloud, input units.
    cls : (N,) ndarray of int
        Class of each row; the soil is ``soil_class``.
    scale : float
        Metres per input unit.
    normal, offset
        The soil plane in input units (``points @ normal + offset`` is a row's height).
    radius : (P,) ndarray of float
        Radius in plan for each place, metres.
    min_points : int
        As :func:`soil_level_near`.

    Returns
    -------
    (P,) ndarray of float
        Levels in metres.
    """
    from laiflow.geometry.area.projected import plane_basis
    from laiflow.geometry.scale.cloud_pass import soil_in_marked_cells

    places = as_points(at)
    rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(places),))
    reach = float(np.max(rad, initial=0.0))
    normal = np.asarray(normal, dtype=np.float64).reshape(3)
    basis = plane_basis(unit_vector(normal))
    at_plan = places @ basis.T
    grid = _near_grid(at_plan, reach) if len(places) and np.isfinite(reach) and reach > 0 else None
    if grid is None:  # no reach, or places too far apart for a grid: gather the soil and ask the tree
        soil = np.flatnonzero(np.asarray(cls) == soil_class)
        pts = np.asarray(points)[soil]
        return soil_levels_near(
            places, pts * scale, (pts @ normal + offset) * scale, normal=normal, radius=rad, min_points=min_points
        )
    lo, cell, mark = grid
    plan, sh = soil_in_marked_cells(
        points, cls, soil_class, scale=scale, basis=basis, normal=normal, offset=offset, lo=lo, cell=cell, mark=mark
    )
    return _levels(plan, sh, at_plan, rad, min_points)


def _levels(plan: np.ndarray, sh: np.ndarray, at_plan: np.ndarray, rad: np.ndarray, min_points: int) -> np.ndarray:
    """Median soil height within each place's radius (a tree of the soil in plan); 0.0 where unseen."""
    out = np.zeros(len(at_plan))
    if len(plan) < min_points:
        return out
    tree = cKDTree(plan)
    for k, (p, r) in enumerate(zip(at_plan, rad)):
        if not r > 0:
            continue
        near = tree.query_ball_point(p, r=float(r))
        if len(near) < min_points:
            continue
        level = float(np.median(sh[near]))
        out[k] = level if abs(level) <= r else 0.0
    return out


#: Cells of the grid :func:`_near_any` marks; over it, a tree query of the places decides.
NEAR_GRID_CELLS = 4_000_000


def _near_grid(at_plan: np.ndarray, reach: float) -> tuple[np.ndarray, float, np.ndarray] | None:
    """A grid of cells ``reach`` wide, marked in each place's cell and its 8 neighbours: ``(lo, cell, mark)``.

    A point within ``reach`` of a place lies in a marked cell. None when the places are spread over
    more than :data:`NEAR_GRID_CELLS` cells.
    """
    cell = reach * (1.0 + 1e-6)  # a point at exactly reach stays within the neighbour cell
    lo = at_plan.min(axis=0) - 2.0 * cell  # two cells of margin: a place's neighbours are on the grid
    shape = np.floor((at_plan.max(axis=0) + 2.0 * cell - lo) / cell).astype(np.int64) + 1
    if not np.all(np.isfinite(lo)) or float(np.prod(shape.astype(float))) > NEAR_GRID_CELLS:
        return None
    mark = np.zeros((int(shape[0]), int(shape[1])), bool)
    pc = np.floor((at_plan - lo) / cell).astype(np.int64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            mark[pc[:, 0] + di, pc[:, 1] + dj] = True
    return lo, cell, mark


def _near_any(plan: np.ndarray, at_plan: np.ndarray, reach: float) -> np.ndarray:
    """Which 2-D points may lie within ``reach`` of some place: every one that does, and a few more.

    The points in the cells :func:`_near_grid` marks, in one pass over the points whatever the
    number of places (a query of a tree of the places costs ``N log P``, and a field has hundreds
    of plants). Places spread so far apart that the grid would pass :data:`NEAR_GRID_CELLS` cells
    are asked of that tree instead, exactly.
    """
    grid = _near_grid(at_plan, reach)
    if grid is None:
        d, _ = cKDTree(at_plan).query(
            plan, distance_upper_bound=reach * (1 + 1e-9), workers=-1
        )  # (the bound is strict)
        return np.isfinite(d)
    lo, cell, mark = grid
    shape = mark.shape
    ij = np.floor((plan - lo) / cell)
    inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
    out = np.zeros(len(plan), bool)
    k = np.flatnonzero(inside)
    out[k] = mark[ij[k, 0].astype(np.int64), ij[k, 1].astype(np.int64)]
    return out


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

    Examples
    --------
    A 1.2 m plant that is 0.48 units tall in the reconstruction:

    >>> scale_from_height(1.2, 0.48)
    2.5
    """
    for name, value in (("h_real_m", h_real_m), ("h_reconstructed", h_reconstructed)):
        if not (isinstance(value, (int, float, np.number)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite height > 0, got {value!r}; measure the plant again")
    return float(h_real_m) / float(h_reconstructed)
