"""Section III-C: one-sided leaf area A_GL (the SOM lattice of Fig. 7 and its triangle sum), and the
projected area A_PGL on an occupancy grid (Eq. 7).

Entry points: :func:`som_leaf_area` (the ``area.som`` stage), :func:`lattice_area` and
:func:`occupancy_area` (``projected.occupancy_grid``); the other estimators' areas are in
:mod:`laiflow.geometry.leaf`.
"""

from __future__ import annotations

from laiflow.geometry.area.batch_som import COLUMNS, MIN_POINTS_PER_NODE, MIN_ROWS, batch_som, default_shape
from laiflow.geometry.area.lattice import lattice_area, lattice_triangles, triangle_areas
from laiflow.geometry.area.projected import (
    DEFAULT_CELL_SIZE_M,
    OccupancyResult,
    occupancy_area,
    plane_basis,
    project_to_plane,
)
from laiflow.geometry.area.som import GRADING, SomResult, som_lattice, som_leaf_area, supported_cells

__all__ = [
    "COLUMNS",
    "DEFAULT_CELL_SIZE_M",
    "GRADING",
    "MIN_POINTS_PER_NODE",
    "MIN_ROWS",
    "OccupancyResult",
    "SomResult",
    "batch_som",
    "default_shape",
    "lattice_area",
    "lattice_triangles",
    "occupancy_area",
    "plane_basis",
    "project_to_plane",
    "som_lattice",
    "som_leaf_area",
    "supported_cells",
    "triangle_areas",
]
