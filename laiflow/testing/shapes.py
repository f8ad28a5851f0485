"""Analytic test geometry with known answers, shared by laiflow's tests and plugins' tests.

Plain functions returning numpy arrays (metres unless said otherwise); every random
choice takes ``rng``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "UP",
    "arch",
    "cylinder",
    "flower_pot",
    "in_a_pot",
    "plant",
    "ribbon",
    "same_partition",
    "straight_strip",
]

#: The up direction of every shape here: +z.
UP = np.array([0.0, 0.0, 1.0])


def ribbon(
    centre: ArrayLike,
    width_dir: ArrayLike,
    width: float,
    spacing: float,
    rng: np.random.Generator | int | None,
    *,
    taper: bool = True,
    hole: tuple[tuple[float, float], float] | None = None,
) -> np.ndarray:
    """Points on a strip of ``width`` around a polyline ``centre``, metres.

    Parameters
    ----------
    centre : (K, 3) array_like of float
        The strip's centre line.
    width_dir : (3,) array_like of float
        Direction across the strip (made normal to the centre line at each sample).
    width : float
        Full width; tapered towards both ends (``sin(pi f) ** 0.5``, at least 0.15 of it) with ``taper``.
    spacing : float
        Grid step along and across, metres; the noise is 0.15 of it.
    rng : Generator, int or None
    hole : ((s, v), r), optional
        Removes a disc of radius ``r`` at arc length ``s``, offset ``v`` across.

    Returns
    -------
    (N, 3) ndarray of float
    """
    rng = np.random.default_rng(rng)
    centre = np.asarray(centre, dtype=float)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(centre, axis=0), axis=1))]
    ts = np.arange(0.0, s[-1], spacing)
    c = np.stack([np.interp(ts, s, centre[:, a]) for a in range(3)], axis=1)
    tan = np.gradient(c, axis=0)
    tan /= np.linalg.norm(tan, axis=1)[:, None]
    b = np.asarray(width_dir, float) - (tan @ np.asarray(width_dir, float))[:, None] * tan
    b /= np.linalg.norm(b, axis=1)[:, None]
    f = ts / s[-1]
    w = width * (np.clip(np.sin(np.pi * f) ** 0.5, 0.15, 1.0) if taper else np.ones_like(f))
    out = []
    for i in range(len(ts)):
        us = np.arange(-w[i] / 2, w[i] / 2 + 1e-12, spacing)
        if hole is not None:
            (hs, hv), hr = hole
            us = us[np.hypot(ts[i] - hs, us - hv) > hr]
        out.append(c[i] + us[:, None] * b[i])
    p = np.concatenate(out)
    return p + rng.normal(0.0, 0.15 * spacing, p.shape)


def cylinder(
    base: ArrayLike,
    axis: ArrayLike,
    radius: float,
    height: float,
    spacing: float,
    rng: np.random.Generator | int | None,
) -> np.ndarray:
    """Points on a cylinder's side standing on ``base`` along ``axis``, metres.

    Parameters
    ----------
    base : (3,) array_like of float
        Centre of the bottom circle.
    axis : (3,) array_like of float
        Direction of the axis (any length).
    radius, height, spacing : float
        Metres; a grid of ``spacing`` along the axis and at least 6 points around, noise 0.15 spacing.
    rng : Generator, int or None

    Returns
    -------
    (N, 3) ndarray of float
    """
    rng = np.random.default_rng(rng)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(axis, a)
    th = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * radius / spacing), 6), endpoint=False)
    hh, tt = np.meshgrid(np.arange(0.0, height, spacing), th)
    p = (
        np.asarray(base, float)
        + hh.ravel()[:, None] * axis
        + radius * (np.cos(tt.ravel())[:, None] * a + np.sin(tt.ravel())[:, None] * b)
    )
    return p + rng.normal(0.0, 0.15 * spacing, p.shape)


def arch(
    start: ArrayLike, direction: ArrayLike, length: float, elevation_deg: float, droop: float, n: int = 300
) -> np.ndarray:
    """Centre line of a leaf leaving ``start`` along the horizontal ``direction``, rising then drooping.

    Parameters
    ----------
    start : (3,) array_like of float
        Metres.
    direction : (3,) array_like of float
        Horizontal direction (any length).
    length : float
        Horizontal-and-rise parameter range, metres (``s`` in ``[0, length]``).
    elevation_deg : float
        Initial angle above the horizontal, degrees.
    droop : float
        Height lost as ``droop * s**2``, 1/metres.
    n : int
        Samples.

    Returns
    -------
    (n, 3) ndarray of float
    """
    s = np.linspace(0.0, length, n)[:, None]
    el = np.deg2rad(elevation_deg)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(start, float) + s * np.cos(el) * d + (s * np.sin(el) - droop * s**2) * UP


def plant(
    rng: np.random.Generator | int | None,
    *,
    base: tuple[float, float] = (0.0, 0.0),
    spacing: float = 0.005,
    n_leaves: int = 6,
    height: float = 0.6,
    hole_leaf: int | None = None,
    stem_from: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A maize-like plant on the soil z = 0: a vertical stem cylinder and alternating arched leaves.

    Parameters
    ----------
    rng : Generator, int or None
    base : (2,) tuple of float
        Plan position of the stem, metres.
    spacing : float
        Point spacing, metres.
    n_leaves : int
    height : float
        Stem height, metres.
    hole_leaf : int, optional
        Leaf that gets a hole of 0.3 of its width halfway along.
    stem_from : float
        Height the stem's points start at (a stem base hidden below it), metres.

    Returns
    -------
    points : (N, 3) ndarray of float
    truth : (N,) ndarray of int
        Leaf index of each point, -1 for the stem.
    """
    rng = np.random.default_rng(rng)
    b = np.array([base[0], base[1], 0.0])
    stem = cylinder(b + stem_from * UP, UP, 0.011, height - stem_from, spacing, rng)
    parts, truth = [stem], [np.full(len(stem), -1)]
    az0 = rng.uniform(0.0, 2 * np.pi)
    for i in range(n_leaves):
        h = max(0.08, stem_from + 0.03) + (height - 0.15 - max(0.0, stem_from - 0.05)) * i / max(n_leaves - 1, 1)
        az = az0 + np.pi * i + rng.normal(0.0, 0.3)
        d = np.array([np.cos(az), np.sin(az), 0.0])
        length = rng.uniform(0.3, 0.5) * (1 - 0.4 * i / n_leaves)
        w = rng.uniform(0.05, 0.08)
        cl = arch(b + 0.012 * d + h * UP, d, length, rng.uniform(25, 55), rng.uniform(0.6, 1.2))
        hole = ((0.5 * length, 0.0), 0.3 * w) if hole_leaf == i else None
        q = ribbon(cl, np.cross(UP, d), w, spacing, rng, hole=hole)
        parts.append(q)
        truth.append(np.full(len(q), i))
    return np.concatenate(parts), np.concatenate(truth)


def straight_strip(
    rng: np.random.Generator | int | None, spacing: float = 0.005, length: float = 0.4, width: float = 0.06
) -> np.ndarray:
    """A :func:`ribbon` along x from (0, 0, 0.2), ``length`` long and ``width`` wide (tapered), metres.

    Returns
    -------
    (N, 3) ndarray of float
    """
    t = np.linspace(0.0, 1.0, 50)[:, None]
    return ribbon(np.array([0.0, 0.0, 0.2]) + t * np.array([length, 0.0, 0.0]), [0, 1, 0], width, spacing, rng)


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two labellings of the same rows group them alike, whatever the label values.

    Parameters
    ----------
    a, b : (N,) ndarray of int

    Returns
    -------
    bool
        True when every label of ``a`` meets exactly one label of ``b`` and back.
    """
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def flower_pot(
    foot_xy: ArrayLike,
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
