"""One maize leaf blade as an exact parametric surface, and its measured truth.

The blade is the image of the parameter rectangle ``u in [0, 1]`` (base to
tip, along the midrib) by ``v in [-1, 1]`` (margin to margin) under
:func:`leaf_surface`. Everything the generator reports about a leaf (area,
midrib length, maximum width) is measured on a fine triangulation of that very
surface, never from a formula, so the truth is exact up to the (tiny)
chord error of the triangulation.

Geometry, in metres, with the leaf inserted at ``origin``:

* midrib: a curve parametrised by arc length ``s = u L`` whose angle from the
  vertical grows from the insertion angle ``theta0`` to the tip angle
  ``theta_tip`` as ``theta(s) = theta0 + (theta_tip - theta0) (s/L)**droop_power``
  (an elastica-like droop: straight near the collar, bending under its weight);
* width: :func:`width_profile`, narrow at the collar, widest at ``u_max``,
  pointed tip;
* cross-section: a V fold, each half-blade raised by ``fold_deg`` above the
  flat blade, fading out towards the tip;
* twist: the blade rotates about the midrib by ``twist_deg`` in total, linear in ``u``;
* wavy margins: a displacement normal to each half-blade of amplitude
  ``wave_amp_m`` times ``|v|**3`` (zero on the midrib), wavelength ``wave_len_m``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LeafParams",
    "grid_triangles",
    "leaf_surface",
    "leaf_truth",
    "mesh_triangle_areas",
    "midrib_curve",
    "width_profile",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LeafParams:
    """Shape of one leaf blade. Lengths in metres, angles in degrees.

    Parameters
    ----------
    origin : (3,) tuple of float
        Insertion point of the midrib (on the stem surface), metres.
    azimuth_deg : float
        Horizontal direction the blade grows toward, degrees from +x.
    length_m : float
        Midrib arc length from collar to tip.
    max_width_m : float
        Maximum width of the flattened blade.
    u_max : float
        Relative position (0-1) of the widest point along the midrib.
    base_width_frac : float
        Width at the collar relative to ``max_width_m``.
    theta0_deg, theta_tip_deg : float
        Angle of the midrib from the vertical at the collar and at the tip
        (above 90 the tip points downward).
    droop_power : float
        Exponent of the droop law (larger: straighter base, sharper bend).
    fold_deg : float
        Angle each half-blade is raised above the flat blade (V fold).
    twist_deg : float
        Total rotation of the blade about the midrib from collar to tip.
    wave_amp_m, wave_len_m, wave_phase : float
        Amplitude, wavelength (along the midrib) and phase of the margin waves.
    """

    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    azimuth_deg: float = 0.0
    length_m: float = 0.6
    max_width_m: float = 0.05
    u_max: float = 0.6
    base_width_frac: float = 0.35
    theta0_deg: float = 35.0
    theta_tip_deg: float = 120.0
    droop_power: float = 2.0
    fold_deg: float = 15.0
    twist_deg: float = 30.0
    wave_amp_m: float = 0.003
    wave_len_m: float = 0.05
    wave_phase: float = 0.0


def width_profile(u: np.ndarray, *, u_max: float = 0.6, base_frac: float = 0.35) -> np.ndarray:
    """Relative blade width along the midrib (1 at the widest point).

    Parameters
    ----------
    u : (M,) ndarray of float
        Relative position along the midrib, 0 at the collar, 1 at the tip.
    u_max : float, optional
        Position of the widest point.
    base_frac : float, optional
        Width at the collar relative to the maximum.

    Returns
    -------
    w : (M,) ndarray of float
        Width relative to the maximum: ``base_frac`` at ``u = 0``, 1 at ``u_max``
        (with zero slope), 0 at the tip (pointed, finite slope).
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    rise = base_frac + (1.0 - base_frac) * np.sin(0.5 * np.pi * np.minimum(u / u_max, 1.0))
    fall = np.cos(0.5 * np.pi * np.clip((u - u_max) / (1.0 - u_max), 0.0, 1.0)) ** 0.9
    return np.where(u <= u_max, rise, fall)


def midrib_curve(p: LeafParams, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Midrib points and unit tangents.

    Parameters
    ----------
    p : LeafParams
    u : (M,) ndarray of float
        Increasing relative positions in [0, 1]; ``u[0]`` must be 0.

    Returns
    -------
    points : (M, 3) ndarray of float, metres
    tangents : (M, 3) ndarray of float, unit vectors
    """
    u = np.asarray(u, dtype=float)
    s = u * p.length_m
    th0, th1 = np.radians(p.theta0_deg), np.radians(p.theta_tip_deg)
    theta = th0 + (th1 - th0) * u**p.droop_power
    # Trapezoid integration of (sin, cos) over arc length: the curve has arc
    # length length_m by construction (up to the discretisation).
    horiz = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(theta[1:]) + np.sin(theta[:-1])) * np.diff(s))])
    vert = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(theta[1:]) + np.cos(theta[:-1])) * np.diff(s))])
    az = np.radians(p.azimuth_deg)
    d = np.array([np.cos(az), np.sin(az), 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    pts = np.asarray(p.origin, dtype=float) + horiz[:, None] * d + vert[:, None] * ez
    tan = np.sin(theta)[:, None] * d + np.cos(theta)[:, None] * ez
    return pts, tan


def leaf_surface(p: LeafParams, n_u: int = 240, n_v: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the blade surface on a regular (u, v) grid.

    Parameters
    ----------
    p : LeafParams
    n_u, n_v : int, optional
        Number of quads along and across the blade (vertices: ``(n_u + 1) x (n_v + 1)``).

    Returns
    -------
    vertices : (n_u + 1, n_v + 1, 3) ndarray of float, metres
    s_m : (n_u + 1, n_v + 1) ndarray of float
        Arc length along the midrib of each vertex, metres.
    lat_m : (n_u + 1, n_v + 1) ndarray of float
        Signed distance across the flattened blade from the midrib, metres.
    """
    # Cluster u samples toward the tip, where the width changes fastest.
    t = np.linspace(0.0, 1.0, n_u + 1)
    u = 1.0 - (1.0 - t) ** 1.15
    v = np.linspace(-1.0, 1.0, n_v + 1)
    c, tan = midrib_curve(p, u)
    az = np.radians(p.azimuth_deg)
    side0 = np.array([-np.sin(az), np.cos(az), 0.0])  # horizontal, across the blade
    up0 = np.cross(tan, side0)  # blade normal before twist
    tw = np.radians(p.twist_deg) * u
    side = np.cos(tw)[:, None] * side0 + np.sin(tw)[:, None] * up0
    up = np.cross(tan, side)
    half_w = 0.5 * p.max_width_m * width_profile(u, u_max=p.u_max, base_frac=p.base_width_frac)
    fold = np.radians(p.fold_deg) * np.clip((1.0 - u) / 0.15, 0.0, 1.0)
    d = np.abs(v)[None, :] * half_w[:, None]  # distance along the surface from the midrib
    sgn = np.sign(v)[None, :]
    rel_w = (half_w / max(half_w.max(), 1e-12))[:, None]
    wave = (
        p.wave_amp_m
        * np.abs(v)[None, :] ** 3
        * rel_w
        * np.sin(2.0 * np.pi * u[:, None] * p.length_m / p.wave_len_m + p.wave_phase)
    )
    cf, sf = np.cos(fold)[:, None], np.sin(fold)[:, None]
    # Each half-blade runs along (sgn cos f, sin f) in the (side, up) plane; waves
    # displace it along its own normal (-sgn sin f, cos f), so they only add width.
    a_side = sgn * (d * cf - wave * sf)
    a_up = d * sf + wave * cf
    verts = c[:, None, :] + a_side[..., None] * side[:, None, :] + a_up[..., None] * up[:, None, :]
    s_m = np.broadcast_to((u * p.length_m)[:, None], d.shape).copy()
    return verts, s_m, sgn * d


def grid_triangles(n_u: int, n_v: int) -> np.ndarray:
    """Triangles of a ``(n_u + 1) x (n_v + 1)`` vertex grid, two per quad.

    Returns
    -------
    triangles : (2 n_u n_v, 3) ndarray of int32
        Indices into the row-major flattened grid.
    """
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a = (i * (n_v + 1) + j).ravel()
    b, c, d = a + 1, a + n_v + 1, a + n_v + 2
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.int32)


def mesh_triangle_areas(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area of each triangle of a mesh, for the truth.

    The method's own is :func:`laiflow.geometry.area.lattice.triangle_areas`; the truth
    does not share the method's code, so a bug there cannot cancel out in a comparison.

    Parameters
    ----------
    vertices : (V, 3) ndarray of float
    triangles : (T, 3) ndarray of int

    Returns
    -------
    areas : (T,) ndarray of float, squared units of ``vertices``
    """
    a = vertices[triangles[:, 0]]
    e1 = vertices[triangles[:, 1]] - a
    e2 = vertices[triangles[:, 2]] - a
    cx = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cy = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cz = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def leaf_truth(vertices: np.ndarray) -> dict[str, float]:
    """Area, midrib length and maximum width measured on a vertex grid.

    Parameters
    ----------
    vertices : (n_u + 1, n_v + 1, 3) ndarray of float, metres
        A grid from :func:`leaf_surface` (``n_v`` even so the midrib is a grid line).

    Returns
    -------
    dict
        ``area_m2`` (one-sided area of the triangulation), ``midrib_length_m``
        (polyline arc length of the centre column), ``max_width_m`` (largest
        margin-to-margin distance measured along the surface, across one row).
    """
    n_u, n_v = vertices.shape[0] - 1, vertices.shape[1] - 1
    area = mesh_triangle_areas(vertices.reshape(-1, 3), grid_triangles(n_u, n_v)).sum()
    mid = vertices[:, n_v // 2]
    midrib = np.linalg.norm(np.diff(mid, axis=0), axis=1).sum()
    across = np.linalg.norm(np.diff(vertices, axis=1), axis=2).sum(axis=1)
    return {"area_m2": float(area), "midrib_length_m": float(midrib), "max_width_m": float(across.max())}
