"""Colours shared by every figure, so a leaf has the same colour in each of them."""

from __future__ import annotations

import colorsys

import numpy as np
from numpy.typing import ArrayLike

from laiflow.cloud import PointClass

__all__ = ["CLASS_COLORS", "CONTEXT_COLOR", "KIND_COLORS", "KIND_NAMES", "instance_colors"]

#: RGB in [0, 1] per point class.
CLASS_COLORS: dict[PointClass, tuple[float, float, float]] = {
    PointClass.GROUND: (0.55, 0.40, 0.24),
    PointClass.STEM: (0.93, 0.62, 0.05),
    PointClass.LEAF: (0.16, 0.63, 0.17),
    PointClass.NOISE: (0.85, 0.10, 0.12),
    PointClass.UNASSIGNED: (0.62, 0.62, 0.62),
}
#: Skeleton node kinds (``Skeleton.kind``): 0 standard, 1 endpoint, 2 intersection.
KIND_NAMES = ("standard node", "endpoint", "intersection")
KIND_COLORS = ((0.25, 0.35, 0.85), (0.90, 0.10, 0.10), (0.95, 0.60, 0.0))
#: Points shown only for context (soil, stems, unassigned) in instance figures.
CONTEXT_COLOR = (0.82, 0.82, 0.82)

_GOLDEN = 0.6180339887498949


def instance_colors(ids: ArrayLike) -> np.ndarray:
    """A distinct, reproducible colour per instance id.

    Hues step by the golden ratio, so consecutive ids (neighbouring leaves of one
    plant) never look alike; the colour depends on the id only.

    Parameters
    ----------
    ids : (K,) ndarray of int
        Non-negative instance ids.

    Returns
    -------
    (K, 3) ndarray of float in [0, 1]
    """
    ids = np.asarray(ids, dtype=np.int64).ravel()
    hues = (0.13 + ids * _GOLDEN) % 1.0
    sat = np.where(ids % 2 == 0, 0.85, 0.65)
    val = np.where(ids % 3 == 0, 0.80, 0.95)
    return np.array([colorsys.hsv_to_rgb(h, s, v) for h, s, v in zip(hues, sat, val)]).reshape(-1, 3)
