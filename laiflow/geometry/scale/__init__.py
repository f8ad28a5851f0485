"""Eq. 8: the metric scale s = h_real / h_reconstructed, with the plant height measured above
the soil at the stem foot; heights above the soil plane for every later step.

:func:`reconstructed_plant_height`, :func:`soil_height_at_foot` and :func:`scale_from_height` make the
scale; :mod:`~laiflow.geometry.scale.cloud_pass` reads a whole cloud's rows in one pass for ``traits.plant``.
"""

from __future__ import annotations

from laiflow.geometry.scale.cloud_pass import grouped_heights, soil_in_marked_cells
from laiflow.geometry.scale.height import (
    cloud_soil_levels_near,
    heights_above_plane,
    highest_supported_index,
    reconstructed_plant_height,
    scale_from_height,
    soil_height_at_foot,
    soil_level_near,
    soil_levels_near,
)

__all__ = [
    "cloud_soil_levels_near",
    "grouped_heights",
    "heights_above_plane",
    "highest_supported_index",
    "reconstructed_plant_height",
    "scale_from_height",
    "soil_height_at_foot",
    "soil_in_marked_cells",
    "soil_level_near",
    "soil_levels_near",
]
