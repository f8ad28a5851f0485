"""What the geometry subpackages share: input checks, point spacing, neighbourhood graphs and geodesics,
voxel grids and thinning, 2-D neighbours and triangulation, and thread helpers (no paper step of its own).

The point spacing (:func:`point_spacing`) is the unit of every density-dependent default.
"""

from __future__ import annotations

from laiflow.geometry._core.checks import as_points, check_up, unit_vector
from laiflow.geometry._core.delaunay2d import delaunay
from laiflow.geometry._core.graph import geodesic_from, graph_components, neighbourhood_graph, pair_components
from laiflow.geometry._core.knn2d import knn_self_2d
from laiflow.geometry._core.spacing import count_own_neighbors, point_spacing, query_own_points, tree_rank
from laiflow.geometry._core.thinning import (
    GRAPH_POINTS,
    Thinning,
    available_cores,
    nearest_kept,
    thin_to_budget,
    workers_for,
)
from laiflow.geometry._core.voxel import VoxelReduction, expand_labels, voxel_downsample, voxel_index

__all__ = [
    "GRAPH_POINTS",
    "Thinning",
    "VoxelReduction",
    "as_points",
    "available_cores",
    "check_up",
    "count_own_neighbors",
    "delaunay",
    "expand_labels",
    "geodesic_from",
    "graph_components",
    "knn_self_2d",
    "nearest_kept",
    "neighbourhood_graph",
    "pair_components",
    "point_spacing",
    "query_own_points",
    "thin_to_budget",
    "tree_rank",
    "unit_vector",
    "voxel_downsample",
    "voxel_index",
    "workers_for",
]
