"""Rough soil: a height field around z = 0 (metres).

The height is a sum of a few long-wave undulations (clods, furrow ridges) plus
fine roughness on a ``cell_m`` grid, scaled so its standard deviation is
``roughness_m``; the mean over the patch is 0 so the soil plane is z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from laiflow.synth.leaf import grid_triangles

__all__ = ["Soil", "make_soil"]


@dataclass(frozen=True)
class Soil:
    """A height field ``z = height(x, y)`` on a regular grid.

    Attributes
    ----------
    x, y : (nx,), (ny,) ndarray of float, metres
        Grid coordinates.
    z : (nx, ny) ndarray of float, metres
        Heights.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear soil height at ``xy`` ((M, 2) metres), clamped to the patch."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        q = np.stack([np.clip(xy[:, 0], self.x[0], self.x[-1]), np.clip(xy[:, 1], self.y[0], self.y[-1])], 1)
        return RegularGridInterpolator((self.x, self.y), self.z)(q)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangulated height field: (V, 3) vertices in metres and (T, 3) int32 triangles."""
        gx, gy = np.meshgrid(self.x, self.y, indexing="ij")
        verts = np.stack([gx, gy, self.z], axis=-1).reshape(-1, 3)
        return verts, grid_triangles(len(self.x) - 1, len(self.y) - 1)


def make_soil(
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    rng: np.random.Generator | int | None = None,
    roughness_m: float = 0.008,
    cell_m: float = 0.02,
) -> Soil:
    """Draw a rough soil patch covering the rectangle ``lo``-``hi``.

    Parameters
    ----------
    lo, hi : (2,) array_like of float, metres
        Opposite corners of the patch.
    rng : Generator or int, optional
    roughness_m : float, optional
        Standard deviation of the soil height.
    cell_m : float, optional
        Grid spacing.

    Returns
    -------
    Soil
    """
    rng = np.random.default_rng(rng)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    nx = max(2, int(np.ceil((hi[0] - lo[0]) / cell_m)) + 1)
    ny = max(2, int(np.ceil((hi[1] - lo[1]) / cell_m)) + 1)
    x, y = np.linspace(lo[0], hi[0], nx), np.linspace(lo[1], hi[1], ny)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    z = np.zeros_like(gx)
    for _ in range(6):
        k = 2.0 * np.pi / rng.uniform(0.15, 0.8)
        a = rng.uniform(0.0, np.pi)
        z += rng.uniform(0.5, 1.0) * np.sin(k * (np.cos(a) * gx + np.sin(a) * gy) + rng.uniform(0, 2 * np.pi))
    z = z / max(z.std(), 1e-12) * 0.8 + rng.normal(0.0, 0.6, z.shape)
    z = (z - z.mean()) / max(z.std(), 1e-12) * roughness_m
    return Soil(x=x, y=y, z=z)
