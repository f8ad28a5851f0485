"""Section III-A: the soil plane by RANSAC (the paper's [24], Fischler & Bolles 1981), with the tests that
accept a plane as soil (band, extent and fill, surface alignment) and the fallback base when there is none
(the stem foot, :func:`fallback_base`), and up from the cloud's shape when neither soil nor ``--up`` gives it
(:func:`estimate_up`).

:func:`fit_ground_plane` is the entry point.
"""

from __future__ import annotations

from laiflow.geometry.ground.acceptance import extent_and_fill, local_normals, soil_band, surface_alignment
from laiflow.geometry.ground.foot import BASE_PERCENTILE, Base, fallback_base
from laiflow.geometry.ground.plane import GroundFit, fit_ground_plane
from laiflow.geometry.ground.ransac import plane_hypotheses, refine_plane, score_planes
from laiflow.geometry.ground.up import UpEstimate, estimate_up

__all__ = [
    "BASE_PERCENTILE",
    "Base",
    "GroundFit",
    "UpEstimate",
    "estimate_up",
    "extent_and_fill",
    "fallback_base",
    "fit_ground_plane",
    "local_normals",
    "plane_hypotheses",
    "refine_plane",
    "score_planes",
    "soil_band",
    "surface_alignment",
]
