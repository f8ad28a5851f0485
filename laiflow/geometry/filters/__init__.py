"""Section III-B, first step: statistical outlier removal and Euclidean cluster extraction
(PCL semantics, the paper's [26]), and the excess-green colour index that tells plants from soil.
"""

from __future__ import annotations

from laiflow.geometry.filters.outliers import statistical_outliers, radius_outliers
from laiflow.geometry.filters.clusters import euclidean_clusters
from laiflow.geometry.filters.colour import excess_green, otsu_threshold

__all__ = [
    "statistical_outliers",
    "radius_outliers",
    "euclidean_clusters",
    "excess_green",
    "otsu_threshold",
]
