"""Analytic test geometry with known answers, shared by laiflow's tests and plugins' tests.

Plain functions returning numpy arrays (metres unless said otherwise); every random
choice takes ``rng``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["flower_pot", "in_a_pot"]


def flower_pot(
    foot_xy: np.ndarray,
    *,
    spacing: float,
    rng: np.random.Generator,
    r_top: float = 0.11,
    r_bottom: float = 0.09,
    depth: float = 0.18,
) -> np.ndarray:
    """A flower pot whose rim is at the soil (z = 0): frustum wall, bottom and the soil disc.

    Parameters
    ----------
    foot_xy : (2,) array_like of float
        Plan position of the pot's axis, metres.
    spacing : float
        Point spacing to sample at, metres (the noise is 0.3 of it).
    rng : numpy.random.Generator
    r_top, r_bottom, depth : float
        Radii of the rim and of the bottom, and the depth below the soil, metres.

    Returns
    -------
    (M, 3) ndarray of float
        The wall, the bottom at ``z = -depth`` and the soil disc inside the rim at ``z = -0.01``.
    """
    n = int(np.pi * (r_top + r_bottom) * np.hypot(depth, r_top - r_bottom) / spacing**2)
    t, a = rng.random(n), rng.uniform(0, 2 * np.pi, n)
    r = r_bottom + (r_top - r_bottom) * t
    parts = [np.c_[r * np.cos(a), r * np.sin(a), depth * (t - 1)]]
    for radius, z in ((r_bottom, -depth), (r_top, -0.01)):
        m = int(np.pi * radius**2 / spacing**2)
        rr, aa = radius * np.sqrt(rng.random(m)), rng.uniform(0, 2 * np.pi, m)
        parts.append(np.c_[rr * np.cos(aa), rr * np.sin(aa), np.full(m, z)])
    pot = np.vstack(parts)
    pot[:, :2] += foot_xy
    return pot + rng.normal(0, 0.3 * spacing, pot.shape)


def in_a_pot(points: np.ndarray, cls: np.ndarray, *, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic plant cut out of its soil, standing in a :func:`flower_pot` under its stem foot.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        A metric, z-up scene of one plant on flat soil at z = 0 (``make_scene(..., transform=False)``).
    cls : (N,) ndarray of int
        Its true point classes (``laiflow.cloud.PointClass``).
    rng : numpy.random.Generator

    Returns
    -------
    points : (M, 3) ndarray of float
        The plant's rows (the soil dropped), then the pot's, sampled at the plant's point spacing.
    in_pot : (M,) ndarray of bool
        The pot's rows.
    """
    from laiflow.cloud import PointClass
    from laiflow.geometry import point_spacing

    cut = points[cls != PointClass.GROUND]
    stem = points[cls == PointClass.STEM]
    foot_xy = stem[stem[:, 2] < stem[:, 2].min() + 0.02, :2].mean(axis=0)
    pot = flower_pot(foot_xy, spacing=point_spacing(cut), rng=rng)
    return np.vstack([cut, pot]), np.r_[np.zeros(len(cut), bool), np.ones(len(pot), bool)]
