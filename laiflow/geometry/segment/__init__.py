"""Section III-B, Eqs. 2-6: Skeleton Kalman Filtering follows midribs from the skeleton's endpoints;
the trajectories split a cluster into leaves and stem, and pieces of one leaf are joined again.

:func:`segment_leaves` is the entry point (:func:`skf_midribs` the filter of Eqs. 2-6,
:func:`merge_fragments` the joining, :func:`trunk_nodes` the stem SKF does not enter).
"""

from __future__ import annotations

from laiflow.geometry.segment.fragments import merge_fragments
from laiflow.geometry.segment.leaves import LeafRules, Segmentation, segment_leaves
from laiflow.geometry.segment.skf import KalmanModel, Midrib, SkfParams, kalman_model, skf_midribs
from laiflow.geometry.segment.trunk import TrunkRules, stem_cylinder, trunk_nodes

__all__ = [
    "KalmanModel",
    "LeafRules",
    "Midrib",
    "Segmentation",
    "SkfParams",
    "TrunkRules",
    "kalman_model",
    "merge_fragments",
    "segment_leaves",
    "skf_midribs",
    "stem_cylinder",
    "trunk_nodes",
]
