"""Checks of the arrays every geometry function takes: points, unit vectors, the up direction."""

from __future__ import annotations

import numpy as np

from laiflow.errors import PointsError, UsageError

__all__ = ["as_points", "check_up", "unit_vector"]


def as_points(points: np.ndarray, *, name: str = "points", min_points: int = 0) -> np.ndarray:
    """Return `points` as a float64 (N, 3) array (a view when possible, never mutated).

    Parameters
    ----------
    points : array_like, shape (N, 3)
    name : str
        Used in the error message.
    min_points : int
        Smallest acceptable N.

    Raises
    ------
    laiflow.errors.PointsError
        (an :class:`~laiflow.errors.InputError` and a :class:`ValueError`) if the
        shape is not (N, 3), N < `min_points` or a coordinate is not finite.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise PointsError(f"{name} must be an (N, 3) array, got shape {pts.shape}; pass x, y, z columns")
    if len(pts) < min_points:
        raise PointsError(f"{name} has {len(pts)} points, at least {min_points} are needed; pass a larger cloud")
    if not np.isfinite(pts).all():
        raise PointsError(f"{name} contains NaN or Inf coordinates; drop those rows first")
    return pts


def unit_vector(vector: np.ndarray, *, name: str = "normal") -> np.ndarray:
    """Return `vector` (3,) scaled to unit length, as a new float64 array.

    Raises
    ------
    ValueError
        If it is not a finite non-zero 3-vector.
    """
    v = np.asarray(vector, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(v)) if v.size == 3 else 0.0
    if not (norm > 0 and np.isfinite(norm)):
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v.tolist()}")
    return v / norm


def check_up(up: np.ndarray) -> np.ndarray:
    """Return ``up`` as a unit (3,) vector (:func:`unit_vector`), or raise :class:`~laiflow.errors.UsageError`."""
    try:
        return unit_vector(up, name="up")
    except ValueError:
        raise UsageError(f"up must be a non-zero 3-vector, got {up!r}; pass the soil plane normal") from None
