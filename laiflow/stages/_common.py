"""Deprecated home of :func:`require_points`, kept for one release (laiflow-csf 0.1 imports it).

Import :func:`laiflow.stages.base.require_points` instead.
"""

from __future__ import annotations

import warnings

from laiflow.stages.base import require_points

__all__ = ["require_points"]

warnings.warn(
    "laiflow.stages._common moved: import require_points from laiflow.stages.base "
    "(this module goes in the next release)",
    DeprecationWarning,
    stacklevel=2,
)
