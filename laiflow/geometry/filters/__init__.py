"""Section III-B, first step: statistical outlier removal and Euclidean cluster extraction
(PCL semantics, the paper's [26]: Rusu et al. 2008, Rusu 2009), and the excess-green colour index
(Woebbecke et al. 1995) with Otsu's threshold (1979) that tells plants from soil.
"""

from __future__ import annotations

from laiflow.geometry.filters.clusters import euclidean_clusters
from laiflow.geometry.filters.colour import excess_green, otsu_threshold
from laiflow.geometry.filters.outliers import radius_outliers, statistical_outliers

__all__ = [
    "euclidean_clusters",
    "excess_green",
    "otsu_threshold",
    "radius_outliers",
    "statistical_outliers",
]
