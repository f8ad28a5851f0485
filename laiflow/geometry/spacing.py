"""Deprecated home of the point-spacing helpers, kept for one release (laiflow 0.1 plugins import it).

Import :func:`laiflow.geometry.point_spacing` (or :mod:`laiflow.geometry._core.spacing`) instead.
"""

from __future__ import annotations

import warnings

from laiflow.geometry._core.checks import as_points, unit_vector
from laiflow.geometry._core.spacing import count_own_neighbors, point_spacing, query_own_points, tree_rank

__all__ = ["as_points", "count_own_neighbors", "point_spacing", "query_own_points", "tree_rank", "unit_vector"]

warnings.warn(
    "laiflow.geometry.spacing moved: import point_spacing from laiflow.geometry (this module goes in the next release)",
    DeprecationWarning,
    stacklevel=2,
)
