"""Section III-B, Fig. 6: a 3D curve skeleton per cluster (the paper's [27]; the geodesic level sets of
Verroust & Lazarus 2000), its nodes typed endpoint, intersection or standard.

:func:`build_skeleton` is the entry point; the node steps (merging, pruning, tips) are in
:mod:`~laiflow.geometry.skeleton.nodes`.
"""

from __future__ import annotations

from laiflow.geometry.skeleton.level_sets import (
    ENDPOINT,
    INTERSECTION,
    STANDARD,
    Skeleton,
    build_skeleton,
    surface_sampling,
)
from laiflow.geometry.skeleton.nodes import add_tips, centroids, merge_small, node_pairs, node_radius, prune

__all__ = [
    "ENDPOINT",
    "INTERSECTION",
    "STANDARD",
    "Skeleton",
    "add_tips",
    "build_skeleton",
    "centroids",
    "merge_small",
    "node_pairs",
    "node_radius",
    "prune",
    "surface_sampling",
]
