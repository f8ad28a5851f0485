"""A field plot as a whole (beyond the paper): its crop rows from the stems (:func:`find_rows`) and
its ground area from the plot itself (:func:`plot_ground_area`), for the LAI per ground area.
"""

from __future__ import annotations

from laiflow.geometry.plot.ground_area import GROUND_AREA_SOURCES, GroundArea, plot_ground_area
from laiflow.geometry.plot.rows import PlotRows, Row, find_rows, hull_area, plant_places

__all__ = [
    "GROUND_AREA_SOURCES",
    "GroundArea",
    "PlotRows",
    "Row",
    "find_rows",
    "hull_area",
    "plant_places",
    "plot_ground_area",
]
