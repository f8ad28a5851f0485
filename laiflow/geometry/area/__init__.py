"""Sections III-C and III-D: one-sided leaf area A_GL (the SOM lattice of Fig. 7 and its triangle sum,
and other estimators), and the projected area A_PGL on an occupancy grid (Eq. 7).
"""

from __future__ import annotations

from laiflow.geometry.area.batch_som import COLUMNS, MIN_ROWS, MIN_POINTS_PER_NODE, default_shape, batch_som
from laiflow.geometry.area.som import SomResult, som_lattice, som_leaf_area, supported_cells, GRADING
from laiflow.geometry.area.lattice import lattice_triangles, lattice_area, triangle_areas
from laiflow.geometry.area.projected import DEFAULT_CELL_SIZE_M, OccupancyResult, occupancy_area, plane_basis, project_to_plane

__all__ = [
    "COLUMNS",
    "MIN_ROWS",
    "MIN_POINTS_PER_NODE",
    "default_shape",
    "batch_som",
    "SomResult",
    "som_lattice",
    "som_leaf_area",
    "supported_cells",
    "GRADING",
    "lattice_triangles",
    "lattice_area",
    "triangle_areas",
    "DEFAULT_CELL_SIZE_M",
    "OccupancyResult",
    "occupancy_area",
    "plane_basis",
    "project_to_plane",
]
