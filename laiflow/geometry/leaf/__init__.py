"""The leaf's own frame, shared by the area estimators (Section III-C) and the leaf traits: a fitted
midrib and mid-surface, the points' (s, t, h) coordinates, the outline and its margins.
"""

from __future__ import annotations

from laiflow.geometry.leaf.model import LeafFrame, LeafCoords
from laiflow.geometry.leaf.fit import leaf_frame, fit_leaf
from laiflow.geometry.leaf.kernels import curve_at, frame_at, arc_terms, arc_from, foot_at, newton_step, surface_at, refine_projection, nearest_vertex
from laiflow.geometry.leaf.working_set import slab_inliers, surface_spacing, SLAB_NEIGHBOURS, WORK_POINTS, working_set, spacing_and_slab
from laiflow.geometry.leaf.margins import robust_end, band_edges, MarginBlur, margin_blur
from laiflow.geometry.leaf.outline import Outline, FlattenResult, LeafFit, fit_once, leaf_outline, outline_edges, flattened_area
from laiflow.geometry.leaf.traits import LeafTraits, leaf_traits, allometric_area, BASE_FRACTION

__all__ = [
    "LeafFrame",
    "LeafCoords",
    "leaf_frame",
    "fit_leaf",
    "curve_at",
    "frame_at",
    "arc_terms",
    "arc_from",
    "foot_at",
    "newton_step",
    "surface_at",
    "refine_projection",
    "nearest_vertex",
    "slab_inliers",
    "surface_spacing",
    "SLAB_NEIGHBOURS",
    "WORK_POINTS",
    "working_set",
    "spacing_and_slab",
    "robust_end",
    "band_edges",
    "MarginBlur",
    "margin_blur",
    "Outline",
    "FlattenResult",
    "LeafFit",
    "fit_once",
    "leaf_outline",
    "outline_edges",
    "flattened_area",
    "LeafTraits",
    "leaf_traits",
    "allometric_area",
    "BASE_FRACTION",
]
