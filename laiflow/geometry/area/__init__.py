"""Section III-C: one-sided leaf area A_GL (the SOM lattice of Fig. 7 and its triangle sum), and the
projected area A_PGL on an occupancy grid (Eq. 7).

Entry points: :func:`kohonen_area` (the ``area.som`` stage: the paper's SOM itself),
:func:`leaf_surface_area` (the ``area.leaf_surface`` stage), :func:`lattice_area` and
:func:`occupancy_area` (``projected.occupancy_grid``); the other estimators' areas are in
:mod:`laiflow.geometry.leaf`.
"""

from __future__ import annotations

from laiflow.geometry.area.batch_som import COLUMNS, MIN_POINTS_PER_NODE, MIN_ROWS, batch_som, default_shape
from laiflow.geometry.area.kohonen import (
    KOHONEN_DEFAULTS,
    UNFOLD_STEPS,
    KohonenResult,
    kohonen_area,
    kohonen_lattice,
    unfold_lattice,
)
from laiflow.geometry.area.lattice import lattice_area, lattice_triangles, triangle_areas
from laiflow.geometry.area.projected import (
    DEFAULT_CELL_SIZE_M,
    OccupancyResult,
    occupancy_area,
    plane_basis,
    project_to_plane,
)
from laiflow.geometry.area.som import GRADING, LeafSurfaceResult, leaf_surface_area, som_lattice, supported_cells

__all__ = [
    "COLUMNS",
    "DEFAULT_CELL_SIZE_M",
    "GRADING",
    "KOHONEN_DEFAULTS",
    "MIN_POINTS_PER_NODE",
    "MIN_ROWS",
    "UNFOLD_STEPS",
    "KohonenResult",
    "LeafSurfaceResult",
    "OccupancyResult",
    "batch_som",
    "default_shape",
    "kohonen_area",
    "kohonen_lattice",
    "lattice_area",
    "lattice_triangles",
    "leaf_surface_area",
    "occupancy_area",
    "plane_basis",
    "project_to_plane",
    "som_lattice",
    "supported_cells",
    "triangle_areas",
    "unfold_lattice",
]
