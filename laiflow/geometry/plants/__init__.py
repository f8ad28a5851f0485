"""Plants of a scene (beyond the paper, which counts leaves only): stem columns standing on the soil
(:func:`find_stems`), and every leaf given whole to the plant whose stem it attaches to (:func:`assign_plants`).
"""

from __future__ import annotations

from laiflow.geometry.plants.owners import leaf_owners
from laiflow.geometry.plants.stems import Stem, assign_plants, find_stems, stems_in_cluster

__all__ = [
    "Stem",
    "assign_plants",
    "find_stems",
    "leaf_owners",
    "stems_in_cluster",
]
