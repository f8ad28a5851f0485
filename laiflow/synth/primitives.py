"""Single-leaf primitives with exactly known one-sided area, length and width.

Each function returns a :class:`LeafSample`: points drawn uniformly by area on
a surface whose area is known analytically (flat strip, disc, strip bent along
a circular arc, strip folded in a V, strip with circular holes) or exactly
computable (the maize-like blade of :mod:`laiflow.synth.leaf`, whose truth is
its own fine triangulation, the very surface the points are drawn on).

The flat-domain primitives are *isometric* images of a planar domain
``(u, v)`` (``u`` along the leaf, ``v`` across, metres): uniform samples of the
domain are uniform samples of the surface, and the area is the domain's.

Measurement artefacts, all optional and all driven by ``rng``:

* ``noise_normal_m``: Gaussian offset along the surface normal (leaf
  "thickness" of multi-view-stereo clouds);
* ``noise_along_rays_m``: Gaussian offset along the ray from ``view_point``
  to each point (MVS depth noise; oblique rays also blur the outline);
* ``outlier_fraction``: extra floaters (``round(fraction * n_points)``),
  uniform in the clean bounding box grown by 10 % of its diagonal, flagged in
  ``is_outlier``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from laiflow.synth.leaf import LeafParams, grid_triangles, leaf_surface, leaf_truth, mesh_triangle_areas

__all__ = [
    "SUITE",
    "LeafSample",
    "bent_strip",
    "disc",
    "flat_strip",
    "folded_strip",
    "holed_strip",
    "maize_blade",
    "make_primitive",
]

logger = logging.getLogger(__name__)

Embed = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class LeafSample:
    """A sampled leaf primitive and its truth.

    Attributes
    ----------
    points : (N, 3) ndarray of float, metres
        Surface samples (with noise) followed by floaters, shuffled.
    area_m2 : float
        One-sided area of the surface (holes excluded).
    area_filled_m2 : float
        Area with the holes filled (equals ``area_m2`` without holes).
    is_outlier : (N,) ndarray of bool
        True for floaters.
    midrib : (M, 3) ndarray of float or None
        Base-to-tip midrib polyline on the surface.
    length_m, max_width_m : float or None
        Midrib arc length and largest margin-to-margin width along the surface.
    name : str
    """

    points: np.ndarray
    area_m2: float
    area_filled_m2: float
    is_outlier: np.ndarray
    midrib: np.ndarray | None = None
    length_m: float | None = None
    max_width_m: float | None = None
    name: str = ""


def _finish(
    surface: np.ndarray,
    normals: np.ndarray,
    gen: np.random.Generator,
    *,
    noise_normal_m: float,
    noise_along_rays_m: float,
    view_point: np.ndarray | None,
    outlier_fraction: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Add measurement noise and floaters; return shuffled points and outlier mask."""
    pts = surface.copy()
    n = len(pts)
    if noise_normal_m > 0:
        pts += gen.normal(0.0, noise_normal_m, n)[:, None] * normals
    if noise_along_rays_m > 0:
        centre = surface.mean(axis=0)
        span = float(np.ptp(surface, axis=0).max())
        vp = centre + span * np.array([0.8, -1.0, 1.5]) if view_point is None else np.asarray(view_point, float)
        ray = pts - vp
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        pts += gen.normal(0.0, noise_along_rays_m, n)[:, None] * ray
    n_out = round(outlier_fraction * n)
    lo, hi = surface.min(axis=0), surface.max(axis=0)
    grow = 0.1 * np.linalg.norm(hi - lo)
    floaters = gen.uniform(lo - grow, hi + grow, size=(n_out, 3))
    allp = np.concatenate([pts, floaters])
    mask = np.concatenate([np.zeros(n, bool), np.ones(n_out, bool)])
    order = gen.permutation(len(allp))
    return allp[order], mask[order]


def _sample_domain(
    n: int,
    u_range: tuple[float, float],
    v_range: tuple[float, float],
    inside: Callable[[np.ndarray, np.ndarray], np.ndarray],
    gen: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Exactly ``n`` uniform samples of a planar domain by rejection from its box."""
    us, vs, got = [], [], 0
    while got < n:
        m = int(1.3 * (n - got)) + 16
        u = gen.uniform(*u_range, m)
        v = gen.uniform(*v_range, m)
        ok = inside(u, v)
        us.append(u[ok])
        vs.append(v[ok])
        got += int(ok.sum())
    return np.concatenate(us)[:n], np.concatenate(vs)[:n]


def _developable(
    name: str,
    embed: Embed,
    area: float,
    area_filled: float,
    u_range: tuple[float, float],
    v_range: tuple[float, float],
    inside: Callable[[np.ndarray, np.ndarray], np.ndarray],
    midrib_uv: tuple[np.ndarray, np.ndarray] | None,
    length: float | None,
    width: float | None,
    art: dict,
) -> LeafSample:
    """Sample an isometric embedding of a planar domain, add the artefacts ``art``."""
    art = dict(art)
    gen = np.random.default_rng(art.pop("rng"))
    u, v = _sample_domain(int(art.pop("n_points")), u_range, v_range, inside, gen)
    surface, normals = embed(u, v)
    pts, mask = _finish(surface, normals, gen, **art)
    midrib = None if midrib_uv is None else embed(*midrib_uv)[0]
    logger.debug("%s: %d points, area %.6g m2", name, len(pts), area)
    return LeafSample(pts, float(area), float(area_filled), mask, midrib, length, width, name)


def _art(scope: dict) -> dict:
    """The sampling and artefact options of a public primitive's call."""
    keys = ("n_points", "noise_normal_m", "noise_along_rays_m", "view_point", "outlier_fraction", "rng")
    return {k: scope[k] for k in keys}


def _strip(name: str, embed: Embed, length_m: float, width_m: float, art: dict) -> LeafSample:
    """A full ``L x W`` strip under an isometric embedding."""
    return _developable(
        name,
        embed,
        length_m * width_m,
        length_m * width_m,
        (0.0, length_m),
        (-width_m / 2, width_m / 2),
        lambda u, v: np.ones(u.shape, bool),
        _axis(length_m),
        length_m,
        width_m,
        art,
    )


def _plane(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = np.column_stack([u, v, np.zeros_like(u)])
    return pts, np.tile([0.0, 0.0, 1.0], (len(u), 1))


def _axis(length_m: float, m: int = 64) -> tuple[np.ndarray, np.ndarray]:
    u = np.linspace(0.0, length_m, m)
    return u, np.zeros_like(u)


def flat_strip(
    length_m: float = 0.5,
    width_m: float = 0.08,
    *,
    n_points: int = 3000,
    noise_normal_m: float = 0.0,
    noise_along_rays_m: float = 0.0,
    view_point: np.ndarray | None = None,
    outlier_fraction: float = 0.0,
    rng: np.random.Generator | int | None = 0,
) -> LeafSample:
    """Rectangle ``[0, L] x [-W/2, W/2]`` in the plane z = 0; area ``L W``.

    Parameters
    ----------
    length_m, width_m : float
        Side lengths, metres.
    n_points : int
        Number of surface samples (floaters come on top).
    noise_normal_m, noise_along_rays_m, view_point, outlier_fraction, rng
        Measurement artefacts, see the module docstring.
    """
    return _strip("flat_strip", _plane, length_m, width_m, _art(locals()))


def disc(
    radius_m: float = 0.1,
    *,
    n_points: int = 3000,
    noise_normal_m: float = 0.0,
    noise_along_rays_m: float = 0.0,
    view_point: np.ndarray | None = None,
    outlier_fraction: float = 0.0,
    rng: np.random.Generator | int | None = 0,
) -> LeafSample:
    """Disc of radius ``r`` centred at ``(r, 0, 0)`` in z = 0; area ``pi r^2``.

    Its "midrib" is the diameter along x (length and width ``2 r``). Other
    parameters as :func:`flat_strip`.
    """
    r = radius_m
    return _developable(
        "disc",
        _plane,
        np.pi * r * r,
        np.pi * r * r,
        (0.0, 2 * r),
        (-r, r),
        lambda u, v: (u - r) ** 2 + v**2 <= r * r,
        _axis(2 * r),
        2 * r,
        2 * r,
        _art(locals()),
    )


def bent_strip(
    length_m: float = 0.5,
    width_m: float = 0.08,
    *,
    radius_m: float = 0.25,
    n_points: int = 3000,
    noise_normal_m: float = 0.0,
    noise_along_rays_m: float = 0.0,
    view_point: np.ndarray | None = None,
    outlier_fraction: float = 0.0,
    rng: np.random.Generator | int | None = 0,
) -> LeafSample:
    """Strip whose length follows a circular arc of radius ``R`` (a cylinder patch).

    The arc lies in the x-z plane, bending downward like a drooping leaf
    (total bend ``L / R`` radians, may exceed pi); area ``L W``. Other
    parameters as :func:`flat_strip`.
    """
    R = radius_m

    def embed(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = u / R
        pts = np.column_stack([R * np.sin(th), v, R * (np.cos(th) - 1.0)])
        nrm = np.column_stack([np.sin(th), np.zeros_like(th), np.cos(th)])
        return pts, nrm

    return _strip("bent_strip", embed, length_m, width_m, _art(locals()))


def folded_strip(
    length_m: float = 0.5,
    width_m: float = 0.08,
    *,
    fold_deg: float = 30.0,
    n_points: int = 3000,
    noise_normal_m: float = 0.0,
    noise_along_rays_m: float = 0.0,
    view_point: np.ndarray | None = None,
    outlier_fraction: float = 0.0,
    rng: np.random.Generator | int | None = 0,
) -> LeafSample:
    """Strip folded in a V along its axis, each half raised by ``fold_deg``.

    ``fold_deg = 0`` is flat; the angle between the halves is
    ``180 - 2 fold_deg`` degrees. ``width_m`` is measured along the surface;
    area ``L W``. Other parameters as :func:`flat_strip`.
    """
    e = np.radians(fold_deg)

    def embed(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sg = np.where(v < 0, -1.0, 1.0)
        pts = np.column_stack([u, v * np.cos(e), np.abs(v) * np.sin(e)])
        nrm = np.column_stack([np.zeros_like(u), -sg * np.sin(e), np.full_like(u, np.cos(e))])
        return pts, nrm

    return _strip("folded_strip", embed, length_m, width_m, _art(locals()))


def holed_strip(
    length_m: float = 0.5,
    width_m: float = 0.08,
    *,
    n_holes: int = 3,
    hole_radius_m: float | None = None,
    n_points: int = 3000,
    noise_normal_m: float = 0.0,
    noise_along_rays_m: float = 0.0,
    view_point: np.ndarray | None = None,
    outlier_fraction: float = 0.0,
    rng: np.random.Generator | int | None = 0,
) -> LeafSample:
    """Flat strip with ``n_holes`` circular holes; area ``L W - n pi r^2``.

    Hole centres are spread evenly along the strip, alternately a little left
    and right of the axis; every hole lies strictly inside the strip.
    ``hole_radius_m`` defaults to ``0.2 W``. ``area_filled_m2`` is ``L W``.
    Other parameters as :func:`flat_strip`.
    """
    r = 0.2 * width_m if hole_radius_m is None else float(hole_radius_m)
    cu = length_m * (np.arange(n_holes) + 0.5) / max(n_holes, 1)
    cv = 0.1 * width_m * np.where(np.arange(n_holes) % 2 == 0, 1.0, -1.0)
    if n_holes and (r + abs(cv[0]) >= width_m / 2 or 2 * r >= length_m / n_holes):
        raise ValueError(f"holes of radius {r:g} m do not fit in the strip; pass a smaller hole_radius_m")

    def inside(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        d2 = (u[:, None] - cu[None]) ** 2 + (v[:, None] - cv[None]) ** 2
        return cast(np.ndarray, (d2 > r * r).all(axis=1))

    full = length_m * width_m
    return _developable(
        "holed_strip",
        _plane,
        full - n_holes * np.pi * r * r,
        full,
        (0.0, length_m),
        (-width_m / 2, width_m / 2),
        inside,
        _axis(length_m),
        length_m,
        width_m,
        _art(locals()),
    )


def maize_blade(
    params: LeafParams | None = None,
    *,
    n_points: int = 3000,
    noise_normal_m: float = 0.0,
    noise_along_rays_m: float = 0.0,
    view_point: np.ndarray | None = None,
    outlier_fraction: float = 0.0,
    rng: np.random.Generator | int | None = 0,
    n_u: int = 400,
    n_v: int = 32,
) -> LeafSample:
    """Maize-like lanceolate blade: width profile, drooping midrib, V fold, twist.

    The surface is :func:`laiflow.synth.leaf.leaf_surface` (one blade model
    for the whole project); its truth (area, midrib length, maximum width) is
    measured on the same fine triangulation the points are drawn from:
    triangles are picked with probability proportional to area and points are
    uniform within each triangle, so the sampling is exactly uniform by area
    on the reported surface.

    Parameters
    ----------
    params : LeafParams, optional
        Blade shape (defaults of :class:`~laiflow.synth.leaf.LeafParams`).
    n_u, n_v : int
        Triangulation resolution along and across (``n_v`` even).
    Other parameters as :func:`flat_strip`.
    """
    p = LeafParams() if params is None else params
    gen = np.random.default_rng(rng)
    grid, _, _ = leaf_surface(p, n_u=n_u, n_v=n_v)
    truth = leaf_truth(grid)
    verts = grid.reshape(-1, 3)
    tris = grid_triangles(n_u, n_v)
    areas = mesh_triangle_areas(verts, tris)
    pick = gen.choice(len(tris), size=int(n_points), p=areas / areas.sum())
    a, b = gen.random(n_points), gen.random(n_points)
    flip = a + b > 1.0
    a, b = np.where(flip, 1.0 - a, a), np.where(flip, 1.0 - b, b)
    p0, p1, p2 = (verts[tris[pick, k]] for k in range(3))
    surface = p0 + a[:, None] * (p1 - p0) + b[:, None] * (p2 - p0)
    nrm = np.cross(p1 - p0, p2 - p0)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    pts, mask = _finish(
        surface,
        nrm,
        gen,
        noise_normal_m=noise_normal_m,
        noise_along_rays_m=noise_along_rays_m,
        view_point=view_point,
        outlier_fraction=outlier_fraction,
    )
    midrib = grid[:, n_v // 2]
    return LeafSample(
        pts,
        truth["area_m2"],
        truth["area_m2"],
        mask,
        midrib,
        truth["midrib_length_m"],
        truth["max_width_m"],
        "maize_blade",
    )


#: The standard primitives (defaults of each function) by name, for tests and benchmarks.
SUITE: dict[str, Callable[..., LeafSample]] = {
    "flat": flat_strip,
    "disc": disc,
    "bent": bent_strip,
    "folded": folded_strip,
    "holes": holed_strip,
    "maize": maize_blade,
}


def make_primitive(
    name: str, seed: int, *, noise_normal_m: float = 0.003, outlier_fraction: float = 0.02, **options: object
) -> LeafSample:
    """One primitive of :data:`SUITE` with its default shape and realistic artefacts.

    Parameters
    ----------
    name : str
        A key of :data:`SUITE`.
    seed : int
    noise_normal_m, outlier_fraction : float
        Thickness noise (default 3 mm) and floaters (default 2 %).
    **options
        Passed to the primitive (shape or other artefacts).
    """
    if name not in SUITE:
        raise ValueError(f"unknown primitive {name!r}; pick one of {sorted(SUITE)}")
    return SUITE[name](noise_normal_m=noise_normal_m, outlier_fraction=outlier_fraction, rng=seed, **options)
