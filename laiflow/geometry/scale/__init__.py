"""Eq. 8: the metric scale s = h_real / h_reconstructed, with the plant height measured above
the soil at the stem foot; heights above the soil plane for every later step.
"""

from __future__ import annotations

from laiflow.geometry.scale.height import heights_above_plane, highest_supported_index, reconstructed_plant_height, scale_from_height, soil_height_at_foot, soil_level_near, soil_levels_near, cloud_soil_levels_near
from laiflow.geometry.scale.cloud_pass import grouped_heights, soil_in_marked_cells

__all__ = [
    "heights_above_plane",
    "highest_supported_index",
    "reconstructed_plant_height",
    "scale_from_height",
    "soil_height_at_foot",
    "soil_level_near",
    "soil_levels_near",
    "cloud_soil_levels_near",
    "grouped_heights",
    "soil_in_marked_cells",
]
