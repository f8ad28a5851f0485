"""The leaf's own frame, shared by the area estimators (Section III-C) and the leaf traits: a fitted
midrib and mid-surface, the points' (s, t, h) coordinates, the outline and its margins.

Entry points: :func:`fit_once` (the frame and outline of a leaf, fitted once and shared),
:func:`flattened_area`, :func:`leaf_traits` and :func:`allometric_area`.
"""

from __future__ import annotations

from laiflow.geometry.leaf.fit import FIT_POINTS_PER_KNOT, fit_leaf, leaf_frame
from laiflow.geometry.leaf.kernels import (
    arc_from,
    arc_terms,
    curve_at,
    foot_at,
    frame_at,
    nearest_vertex,
    newton_step,
    refine_projection,
    surface_at,
)
from laiflow.geometry.leaf.margins import MarginBlur, band_edges, margin_blur, robust_end
from laiflow.geometry.leaf.model import LeafCoords, LeafFrame
from laiflow.geometry.leaf.outline import (
    FlattenResult,
    LeafFit,
    Outline,
    fit_once,
    flattened_area,
    leaf_outline,
    outline_edges,
)
from laiflow.geometry.leaf.traits import BASE_FRACTION, LeafTraits, allometric_area, leaf_traits
from laiflow.geometry.leaf.working_set import (
    LEAF_POINTS,
    SLAB_NEIGHBOURS,
    even_subset,
    slab_inliers,
    spacing_and_slab,
    surface_spacing,
    working_set,
)

__all__ = [
    "BASE_FRACTION",
    "FIT_POINTS_PER_KNOT",
    "LEAF_POINTS",
    "SLAB_NEIGHBOURS",
    "FlattenResult",
    "LeafCoords",
    "LeafFit",
    "LeafFrame",
    "LeafTraits",
    "MarginBlur",
    "Outline",
    "allometric_area",
    "arc_from",
    "arc_terms",
    "band_edges",
    "curve_at",
    "even_subset",
    "fit_leaf",
    "fit_once",
    "flattened_area",
    "foot_at",
    "frame_at",
    "leaf_frame",
    "leaf_outline",
    "leaf_traits",
    "margin_blur",
    "nearest_vertex",
    "newton_step",
    "outline_edges",
    "refine_projection",
    "robust_end",
    "slab_inliers",
    "spacing_and_slab",
    "surface_at",
    "surface_spacing",
    "working_set",
]
