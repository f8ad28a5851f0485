"""Small helpers shared by the built-in stages."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import StageError
from laiflow.flow.data import FlowData


def plant_mask(data: FlowData) -> np.ndarray:
    """Rows still candidates for plant material: not ground, not noise."""
    c = data.cloud.cls
    return (c != PointClass.GROUND) & (c != PointClass.NOISE)


def require_points(stage: str, n: int, need: int, what: str, hint: str) -> None:
    """Raise a one-line StageError when fewer than ``need`` points are left."""
    if n < need:
        raise StageError(stage, f"only {n} {what} left, at least {need} are needed; {hint}")
