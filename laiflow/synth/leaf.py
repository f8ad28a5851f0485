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

The shape models of :mod:`laiflow.synth.models` add terms that are off (zero)
by default; a blade with every one of them off is built by exactly the code
above, so today's scenes are unchanged bit for bit:

* tip shape: the width falls from its maximum to the tip as
  ``(1 - tip_shape) cos(pi x / 2)**0.9 + tip_shape sqrt(1 - x**4)``
  (``x`` from the widest point to the tip): 0 pointed (today), 1 blunt;
* twist concentrated mid-blade: the twist angle follows a tanh step centred
  at ``twist_centre`` (relative position) of width ``twist_width``,
  normalised to 0 at the collar and ``twist_deg`` at the tip;
* cross-section: each half-blade is a plane curve parametrised by arc
  length (so rolling and curling keep the width), turning by a fold at the
  midrib (``fold_deg +- fold_asymmetry_deg / 2``), a margin curl (the
  direction turns by ``curl_deg`` over the outer ``curl_width`` of the
  half-width, a smoothstep) and a roll (the whole section turns by
  ``roll_deg`` from margin to margin, the curvature growing linearly from
  one margin to the other by ``1 -+ roll_spiral``, so a roll past 360 deg is a
  spiral whose halves overlap without touching); halves of widths
  ``(1 +- width_asymmetry) / 2`` of the width; a midrib ridge (``ridge_m`` > 0)
  or groove (< 0), a Gaussian bump of half-width ``ridge_width_m``;
* margin ruffles: a displacement along the section's normal of amplitude
  ``ruffle_amp_m`` times the relative width times
  ``clip((|v| - ruffle_from) / (1 - ruffle_from), 0, 1)**2`` (growing toward
  the margin), a sine of wavelength ``ruffle_len_m`` (the left half
  ``ruffle_len_ratio`` times that) with one phase per half.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

__all__ = [
    "LeafParams",
    "blade_half_widths",
    "grid_triangles",
    "leaf_surface",
    "leaf_truth",
    "mesh_triangle_areas",
    "midrib_curve",
    "twist_fraction",
    "unrolled",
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
    tip_shape : float
        0 pointed (today) ... 1 blunt (see the module notes).
    twist_centre, twist_width : float or None, float
        Relative position and width of a twist concentrated mid-blade; None:
        the twist grows linearly along the midrib.
    width_asymmetry : float
        The right half (``v > 0``) spans ``(1 + a) / 2`` of the width, the left
        ``(1 - a) / 2``; in (-1, 1).
    fold_asymmetry_deg : float
        The right half is folded by ``fold_deg + d / 2``, the left by ``fold_deg - d / 2``.
    curl_deg, curl_width : float
        Margin curl: the section turns up by ``curl_deg`` over the outer
        ``curl_width`` (relative) of each half-width.
    ridge_m, ridge_width_m : float
        Midrib ridge (> 0, toward the blade's upper side) or groove (< 0), metres.
    ruffle_amp_m, ruffle_len_m, ruffle_from : float
        Margin ruffles: amplitude (metres), wavelength along the midrib (metres)
        and relative half-width where they start.
    ruffle_phase : (2,) tuple of float
        Phase of the ruffles on the right and the left half, radians.
    ruffle_len_ratio : float
        Wavelength of the left half's ruffles relative to the right half's.
    roll_deg, roll_spiral : float
        Angle the cross-section turns from margin to margin (0 flat; 120-240 a
        cupped, past 360 a rolled whorl leaf whose halves overlap) and the
        relative change of its curvature across the width (a spiral).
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
    tip_shape: float = 0.0
    twist_centre: float | None = None
    twist_width: float = 0.2
    width_asymmetry: float = 0.0
    fold_asymmetry_deg: float = 0.0
    curl_deg: float = 0.0
    curl_width: float = 0.15
    ridge_m: float = 0.0
    ridge_width_m: float = 0.004
    ruffle_amp_m: float = 0.0
    ruffle_len_m: float = 0.05
    ruffle_from: float = 0.5
    ruffle_phase: tuple[float, float] = (0.0, 0.0)
    ruffle_len_ratio: float = 1.0
    roll_deg: float = 0.0
    roll_spiral: float = 0.0

    @property
    def plain(self) -> bool:
        """True when every shape-model term is off: the blade of today's generator."""
        return (
            self.tip_shape == 0.0
            and self.twist_centre is None
            and self.width_asymmetry == 0.0
            and self.fold_asymmetry_deg == 0.0
            and self.curl_deg == 0.0
            and self.ridge_m == 0.0
            and self.ruffle_amp_m == 0.0
            and self.roll_deg == 0.0
        )

    @property
    def kind(self) -> str:
        """``"rolled"`` (roll past 360 deg), ``"cupped"`` (any other roll) or ``"blade"``."""
        return "rolled" if self.roll_deg > 360.0 else "cupped" if self.roll_deg > 0.0 else "blade"


def width_profile(u: np.ndarray, *, u_max: float = 0.6, base_frac: float = 0.35, tip_shape: float = 0.0) -> np.ndarray:
    """Relative blade width along the midrib (1 at the widest point).

    Parameters
    ----------
    u : (M,) ndarray of float
        Relative position along the midrib, 0 at the collar, 1 at the tip.
    u_max : float, optional
        Position of the widest point.
    base_frac : float, optional
        Width at the collar relative to the maximum.
    tip_shape : float, optional
        0 (today): a pointed tip, ``cos(pi x / 2)**0.9`` from the widest point
        (``x = 0``) to the tip (``x = 1``); 1: a blunt, rounded tip
        ``sqrt(1 - x**4)``; in between a blend of the two.

    Returns
    -------
    w : (M,) ndarray of float
        Width relative to the maximum: ``base_frac`` at ``u = 0``, 1 at ``u_max``
        (with zero slope), 0 at the tip.
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    rise = base_frac + (1.0 - base_frac) * np.sin(0.5 * np.pi * np.minimum(u / u_max, 1.0))
    x = np.clip((u - u_max) / (1.0 - u_max), 0.0, 1.0)
    fall = np.cos(0.5 * np.pi * x) ** 0.9
    if tip_shape:
        fall = (1.0 - tip_shape) * fall + tip_shape * np.sqrt(np.clip(1.0 - x**4, 0.0, None))
    return np.where(u <= u_max, rise, fall)


def blade_half_widths(p: LeafParams, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Widths of the right (``v > 0``) and left half-blade along the midrib.

    Parameters
    ----------
    p : LeafParams
    u : (M,) ndarray of float
        Relative positions along the midrib.

    Returns
    -------
    right, left : (M,) ndarray of float, metres
        Flattened distance from the midrib to each margin; they sum to the blade's width.
    """
    w = p.max_width_m * width_profile(u, u_max=p.u_max, base_frac=p.base_width_frac, tip_shape=p.tip_shape)
    return 0.5 * (1.0 + p.width_asymmetry) * w, 0.5 * (1.0 - p.width_asymmetry) * w


def twist_fraction(p: LeafParams, u: np.ndarray) -> np.ndarray:
    """Share of the total twist reached at relative positions ``u``, 0 at the collar, 1 at the tip.

    Linear in ``u`` when ``p.twist_centre`` is None, else a tanh step centred at
    ``twist_centre`` of width ``twist_width`` (both relative to the length).
    """
    u = np.asarray(u, dtype=float)
    if p.twist_centre is None:
        return u
    c, w = p.twist_centre, max(p.twist_width, 1e-3)
    lo, hi = np.tanh(-c / w), np.tanh((1.0 - c) / w)
    return (np.tanh((u - c) / w) - lo) / (hi - lo)


def unrolled(p: LeafParams) -> LeafParams:
    """The same blade with its roll undone (flat cross-section apart from fold and curl)."""
    return replace(p, roll_deg=0.0, roll_spiral=0.0)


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

    Notes
    -----
    ``u`` samples cluster toward the tip, ``v`` samples are uniform except
    near a curled margin or a midrib ridge (:func:`_v_grid`). A blade with
    every shape-model term off (``p.plain``) is built by today's code,
    operation for operation.
    """
    if not p.plain:
        return _model_surface(p, n_u, n_v)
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


def _v_grid(p: LeafParams, n_v: int) -> np.ndarray:
    """(n_v + 1,) relative positions across the blade, -1 (left margin) to 1, symmetric.

    Uniform, except that a margin curl puts four times the density over the
    outer ``1.25 curl_width`` of each half eight times the density and a midrib ridge adds up to three
    times the density near the midrib (over 2.5 ridge widths at the widest point).
    """
    if (p.curl_deg == 0.0 and p.ridge_m == 0.0) or n_v < 8:
        return np.linspace(-1.0, 1.0, n_v + 1)
    t = np.linspace(0.0, 1.0, 4097)
    rho = np.ones_like(t)
    if p.curl_deg:
        rho += 7.0 * (t >= 1.0 - min(0.5, 1.25 * p.curl_width))
    if p.ridge_m:
        tau = 2.5 * p.ridge_width_m / max(0.5 * p.max_width_m * (1.0 - abs(p.width_asymmetry)), 1e-6)
        rho += 3.0 * np.exp(-((t / tau) ** 2))
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]))])
    half = np.interp(np.linspace(0.0, 1.0, n_v // 2 + 1), cdf / cdf[-1], t)
    half[0], half[-1] = 0.0, 1.0
    return np.concatenate([-half[::-1], half[1:]])


def _section_turn(p: LeafParams, t: np.ndarray, side: int) -> np.ndarray:
    """Turning angle (radians) of one half's cross-section at relative half-width ``t`` (0 midrib, 1 margin).

    ``side`` is +1 for the right half, -1 for the left; both turn up (toward the
    blade's upper side) for positive curl and roll.
    """
    turn = np.zeros_like(t)
    if p.roll_deg:
        # Curvature k0 (1 - side e t) across the half: largest at the left margin, smallest at the right.
        turn = turn + 0.5 * np.radians(p.roll_deg) * (t - side * 0.5 * p.roll_spiral * t**2)
    if p.curl_deg:
        cw = max(p.curl_width, 1e-3)
        x = np.clip((t - (1.0 - cw)) / cw, 0.0, 1.0)
        turn = turn + np.radians(p.curl_deg) * x * x * (3.0 - 2.0 * x)
    return turn


def _half_section(p: LeafParams, t: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """One half's cross-section before the fold, per unit half-width.

    Returns
    -------
    q : (2, M) ndarray of float
        (outward, up) position at relative arc length ``t`` from the midrib,
        the integral of the unit tangent ``(cos turn, sin turn)``.
    turn : (M,) ndarray of float
        Turning angle at ``t``, radians.
    """
    if p.roll_deg == 0.0 and p.curl_deg == 0.0:
        return np.stack([t, np.zeros_like(t)]), np.zeros_like(t)
    fine, qx, qy = _section_table(p.roll_deg, p.roll_spiral, p.curl_deg, p.curl_width, side)
    return np.stack([np.interp(t, fine, qx), np.interp(t, fine, qy)]), _section_turn(p, t, side)


@lru_cache(maxsize=256)
def _section_table(
    roll_deg: float, roll_spiral: float, curl_deg: float, curl_width: float, side: int, n_fine: int = 8193
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trapezoid integral of the section's unit tangent on ``n_fine`` points of [0, 1] (see :func:`_half_section`)."""
    p = LeafParams(roll_deg=roll_deg, roll_spiral=roll_spiral, curl_deg=curl_deg, curl_width=curl_width)
    fine = np.linspace(0.0, 1.0, n_fine)
    g = _section_turn(p, fine, side)
    h = fine[1] - fine[0]
    qx = np.concatenate([[0.0], np.cumsum(0.5 * h * (np.cos(g[1:]) + np.cos(g[:-1])))])
    qy = np.concatenate([[0.0], np.cumsum(0.5 * h * (np.sin(g[1:]) + np.sin(g[:-1])))])
    for a in (fine, qx, qy):
        a.setflags(write=False)
    return fine, qx, qy


def _model_surface(p: LeafParams, n_u: int, n_v: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`leaf_surface` with the shape-model terms (see the module notes)."""
    t_u = np.linspace(0.0, 1.0, n_u + 1)
    u = 1.0 - (1.0 - t_u) ** 1.15
    v = _v_grid(p, n_v)
    c, tan = midrib_curve(p, u)
    az = np.radians(p.azimuth_deg)
    side0 = np.array([-np.sin(az), np.cos(az), 0.0])
    up0 = np.cross(tan, side0)
    tw = np.radians(p.twist_deg) * twist_fraction(p, u)
    side = np.cos(tw)[:, None] * side0 + np.sin(tw)[:, None] * up0
    up = np.cross(tan, side)
    hw_r, hw_l = blade_half_widths(p, u)
    rel_w = ((hw_r + hw_l) / max(float((hw_r + hw_l).max()), 1e-12))[:, None]
    fade = np.clip((1.0 - u) / 0.15, 0.0, 1.0)
    sgn = np.sign(v)
    t = np.abs(v)
    s_along = u * p.length_m
    a_side = np.zeros((n_u + 1, n_v + 1))
    a_up = np.zeros((n_u + 1, n_v + 1))
    lat = np.zeros((n_u + 1, n_v + 1))
    for sd, hw, fold_deg, lam, phase in (
        (1, hw_r, p.fold_deg + 0.5 * p.fold_asymmetry_deg, p.ruffle_len_m, p.ruffle_phase[0]),
        (-1, hw_l, p.fold_deg - 0.5 * p.fold_asymmetry_deg, p.ruffle_len_m * p.ruffle_len_ratio, p.ruffle_phase[1]),
    ):
        cols = np.flatnonzero(sgn == sd)
        tc = t[cols]
        q, _ = _half_section(p, tc, sd)
        fold = (np.radians(fold_deg) * fade)[:, None]
        cf, sf = np.cos(fold), np.sin(fold)
        # Section point and normal, rotated by the fold: outward o, up y.
        o = hw[:, None] * (cf * q[0][None, :] - sf * q[1][None, :])
        y = hw[:, None] * (sf * q[0][None, :] + cf * q[1][None, :])
        # Waves and ruffles move a curled margin band as a rigid piece: their
        # size and direction there are those at the start of the curl.
        tw_ = np.minimum(tc, 1.0 - p.curl_width) if p.curl_deg else tc
        ang = fold + _section_turn(replace(p, curl_deg=0.0), tw_, sd)[None, :]
        no, ny = -np.sin(ang), np.cos(ang)
        wave = np.sin(2.0 * np.pi * s_along[:, None] / p.wave_len_m + p.wave_phase)
        disp = p.wave_amp_m * tw_[None, :] ** 3 * rel_w * wave
        if p.ruffle_amp_m:
            grow = np.clip((tw_ - p.ruffle_from) / max(1.0 - p.ruffle_from, 1e-6), 0.0, 1.0) ** 2
            disp = disp + p.ruffle_amp_m * grow[None, :] * rel_w * np.sin(2.0 * np.pi * s_along[:, None] / lam + phase)
        o = o + disp * no
        y = y + disp * ny
        if p.ridge_m:
            y = y + p.ridge_m * np.exp(-((hw[:, None] * tc[None, :] / p.ridge_width_m) ** 2))
        a_side[:, cols] = sd * o
        a_up[:, cols] = y
        lat[:, cols] = sd * hw[:, None] * tc[None, :]
    mid = np.flatnonzero(sgn == 0)
    if p.ridge_m:
        a_up[:, mid] = p.ridge_m
    verts = c[:, None, :] + a_side[..., None] * side[:, None, :] + a_up[..., None] * up[:, None, :]
    s_m = np.broadcast_to(s_along[:, None], lat.shape).copy()
    return verts, s_m, lat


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
