"""What the geometry subpackages share: input checks, point spacing, neighbourhood graphs,
voxel thinning, planes, 2-D neighbours and triangulation, and thread helpers (no paper step of its own).
"""

from __future__ import annotations

from laiflow.geometry._core.spacing import as_points, unit_vector, point_spacing, query_own_points, count_own_neighbors, tree_rank
from laiflow.geometry._core.graph import check_up, geodesic_from, graph_components, neighbourhood_graph
from laiflow.geometry._core.thinning import WORK_POINTS, Thinning, available_cores, nearest_kept, thin_to_budget, workers_for
from laiflow.geometry._core.voxel import VoxelReduction, voxel_index, voxel_downsample, expand_labels
from laiflow.geometry._core.knn2d import knn_self_2d
from laiflow.geometry._core.delaunay2d import delaunay

__all__ = [
    "as_points",
    "unit_vector",
    "point_spacing",
    "query_own_points",
    "count_own_neighbors",
    "tree_rank",
    "check_up",
    "geodesic_from",
    "graph_components",
    "neighbourhood_graph",
    "WORK_POINTS",
    "Thinning",
    "available_cores",
    "nearest_kept",
    "thin_to_budget",
    "workers_for",
    "VoxelReduction",
    "voxel_index",
    "voxel_downsample",
    "expand_labels",
    "knn_self_2d",
    "delaunay",
]
