"""The ground area of a plot, from the plot itself: for the LAI per ground area.

The agronomic LAI is leaf area per unit ground area. The ground a plot's plants stand on is
its rows' length times the row spacing: each row owns half a row spacing on either side of
its line, and half a plant spacing beyond its end stems, so a row whose end stems stand
``k`` plant spacings ``p`` apart holds ``k + 1`` plant places and is ``(k + 1) p`` long (with
``p`` given, the span rounded to whole spacings: the stems' jitter along the row is not ground;
with ``p`` measured, the span as measured plus ``p``). That area
does not change with the number of stems found (a gap in a row is ground too), unlike the
plant count times the spacings. Without rows (a single row and no row spacing), the extent
of the soil seen is the ground: the area of the convex hull of the soil points in the soil
plane.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from laiflow.geometry.plot.rows import PlotRows, hull_area, plant_places

__all__ = ["GROUND_AREA_SOURCES", "GroundArea", "plot_ground_area"]

#: What ``ground_area_source`` in result.json can say (docs/result-schema.md).
GROUND_AREA_SOURCES = ("ground_area_option", "rows_given_spacing", "rows_measured_spacing", "soil_hull")


@dataclass(frozen=True)
class GroundArea:
    """A plot's ground area and where it came from (one of ``GROUND_AREA_SOURCES``)."""

    area_m2: float
    source: str
    #: The plant count the given planting geometry implies for the area: area / (row spacing x plant
    #: spacing); for rows, their plant places (gaps included). None without the planting geometry.
    implied_plants: float | None = None


def _rows_area(rows: PlotRows, row_spacing: float, plant_spacing: float, *, whole: bool) -> float:
    """Rows' length x row spacing: a row is its span plus one plant spacing long.

    ``whole``: the span in whole plant spacings (a given spacing; the stems' jitter along the row
    is not ground); else as measured (a measured spacing's error would be multiplied by the places).
    """
    if whole:
        return float(plant_places(rows, plant_spacing) * plant_spacing * row_spacing)
    return float(sum(r.span_m + plant_spacing for r in rows.rows) * row_spacing)


def plot_ground_area(
    rows: PlotRows,
    soil_xy: np.ndarray | Callable[[], np.ndarray | None] | None,
    *,
    ground_area_m2: float | None = None,
    row_spacing_m: float | None = None,
    plant_spacing_m: float | None = None,
) -> GroundArea | None:
    """The plot's ground area: ``--ground-area``, else the rows', else the soil's hull; None when none is known.

    Parameters
    ----------
    rows : PlotRows
        The rows found from the stems (:func:`~laiflow.geometry.plot.rows.find_rows`).
    soil_xy : (M, 2) ndarray of float, callable or None
        Soil points in the soil plane, metres (None or fewer than 3: no soil seen); or a function
        returning them, called only when neither the option nor the rows give the area.
    ground_area_m2 : float, optional
        ``--ground-area``: taken as it is.
    row_spacing_m, plant_spacing_m : float, optional
        ``--row-spacing``, ``--plant-spacing``: the rows' length (span in whole plant spacings,
        plus one) times the row spacing; without them both spacings are measured from the stems
        (a row is then its span plus one plant spacing long), which needs two rows and a row of
        two plants.
    """
    given = row_spacing_m is not None and plant_spacing_m is not None
    row_s, plant_s = float(row_spacing_m or 0.0), float(plant_spacing_m or 0.0)  # read only when given
    found: GroundArea | None = None
    if ground_area_m2 is not None:
        found = GroundArea(float(ground_area_m2), "ground_area_option")
    elif given and rows.rows:
        area = _rows_area(rows, row_s, plant_s, whole=True)
        found = GroundArea(area, "rows_given_spacing")
    elif rows.row_spacing_m and rows.plant_spacing_m:
        area = _rows_area(rows, rows.row_spacing_m, rows.plant_spacing_m, whole=False)
        found = GroundArea(area, "rows_measured_spacing")
    else:
        soil = soil_xy() if callable(soil_xy) else soil_xy
        if soil is not None and (hull := hull_area(soil)) is not None and hull > 0:
            found = GroundArea(hull, "soil_hull")
    if found is None or not given:
        return found
    if found.source == "rows_given_spacing":
        implied = float(plant_places(rows, plant_s))  # the same, without the rounding of a product
    else:
        implied = found.area_m2 / (row_s * plant_s)
    return GroundArea(found.area_m2, found.source, implied)
