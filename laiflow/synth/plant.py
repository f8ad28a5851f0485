"""A maize plant at a vegetative stage (V5-V10 today, V3-V12 with a shape model): tapered stem plus leaf blades.

Biometrics (metres), for a plant at stage ``Vn`` with ``n`` leaves and a
per-plant vigour factor ``k`` (log-normal, ~10 %):

* stem height ``H = k (0.10 + 0.06 (n - 4))`` (0.16 m at V5, 0.46 m at V10),
  base radius 8-12 mm tapering linearly to 45 % at the top, closed by a cone;
* leaf ``i = 1..n`` inserted at height ``0.03 + (H - 0.03) ((i - 1)/(n - 1))**1.3``
  on alternating sides (azimuth ``phi0 + 180 i`` degrees with jitter, clipped to +-20);
* leaf length over rank: a bell peaking at rank ``0.65 n``, from ~0.5 of the
  longest at the bottom to the longest ``L_max = k (0.55 + 0.07 (n - 5))``
  (0.55 m at V5, 0.9 m at V10); top leaves shorter again;
* maximum width 5-10 % of the length (7.5 % +- 1 %), widest at 55-65 %;
* insertion angle from the vertical 50 deg (bottom) to 20 deg (top), tip angle
  150 deg (bottom, drooping below horizontal) to 95 deg (top), each +- jitter.

With a shape model (:mod:`laiflow.synth.models`) the same draws are made,
then the model's fields replace theirs with draws of their own; it may add:

* whorl leaves above the stage's leaves, inserted at the stem top, erect
  (insertion 2-10 deg, tip 3-25 deg more), 6-9 % as wide as long, neither
  folded nor wavy: the top one rolled (its halves overlapping), the others cupped;
* leaf sheaths: a sleeve around the stem from each blade's insertion down
  1-1.5 internodes (stem class, not leaf area), ``SHEATH_GAP_M`` outside the
  stem and every younger sheath it covers; the blade starts on its sheath;
* arching midribs solved for a tip drop, and blades bent down about their
  collar until they rest on the blade of their side two ranks below
  (within ``REST_GAP_M``, never through it, at most ``REST_MAX_DEG``; a
  blade that would first come closer than the clearance to the soil does not rest).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TYPE_CHECKING, cast

import numpy as np

from laiflow.synth.leaf import LeafParams, grid_triangles, leaf_surface, midrib_curve

if TYPE_CHECKING:
    from laiflow.synth.models import ShapeModel

__all__ = [
    "LEAF_DRAWS",
    "PLANT_DRAWS",
    "PlantGeometry",
    "arch_leaf",
    "make_plant",
    "plant_reach",
    "sheath_meshes",
    "stem_mesh",
]

logger = logging.getLogger(__name__)

#: Uniform draws a shape model takes per plant and per leaf (fixed, whatever the model).
PLANT_DRAWS, LEAF_DRAWS = 4, 32
#: Radial gap of a sheath over the stem or the sheath inside it, metres.
SHEATH_GAP_M = 0.001
#: A resting blade ends this close to the blade beneath, metres; it is bent by at most REST_MAX_DEG.
REST_GAP_M, REST_MAX_DEG = 0.001, 45.0
#: Midribs stay this far above the stem foot, metres.
CLEARANCE_M = 0.04


@dataclass
class PlantGeometry:
    """Geometry of one plant (metres, z up).

    Attributes
    ----------
    base : (3,) ndarray of float
        Stem foot on the soil surface.
    stage : int
        Vegetative stage ``n`` of ``Vn`` (number of leaves).
    stem_height_m, stem_radius_m : float
        Stem height above ``base`` and radius at the base.
    leaves : list of LeafParams
        Blades from the lowest to the highest (whorl leaves last).
    whorl_leaves : int
        How many of the last ``leaves`` are rolled or cupped whorl leaves.
    sheaths : tuple of (z0, z1, gap)
        Leaf sheaths: heights above ``base`` (metres) and radial gap over the stem surface.
    resting_on : dict of int to int
        Blade index -> index of the blade it rests on.
    """

    base: np.ndarray
    stage: int
    stem_height_m: float
    stem_radius_m: float
    leaves: list[LeafParams] = field(default_factory=list)
    whorl_leaves: int = 0
    sheaths: tuple[tuple[float, float, float], ...] = ()
    resting_on: dict[int, int] = field(default_factory=dict)


def make_plant(
    base: np.ndarray,
    *,
    stage: int,
    rng: np.random.Generator | np.random.SeedSequence | int | None = None,
    fold_deg: float = 15.0,
    wave_amp_m: float = 0.003,
    model: ShapeModel | None = None,
    shape_rng: np.random.Generator | np.random.SeedSequence | int | None = None,
) -> PlantGeometry:
    """Draw a plant's biometrics.

    Parameters
    ----------
    base : (3,) array_like of float, metres
        Stem foot (x, y on the field, z the soil height there).
    stage : int
        Vegetative stage, 5-10 (other values >= 2 work but are extrapolated).
    rng : Generator, SeedSequence or int, optional
    fold_deg : float, optional
        Mean V-fold angle of the blades, degrees (each leaf +- 5).
    wave_amp_m : float, optional
        Mean margin-wave amplitude, metres (each leaf x 0.5-1.5).
    model : ShapeModel, optional
        Leaf-shape and plant-build ranges; None: today's generator.
    shape_rng : Generator, SeedSequence or int, optional
        The model's own draws (``PLANT_DRAWS`` then ``LEAF_DRAWS`` per leaf).

    Returns
    -------
    PlantGeometry
    """
    rng = np.random.default_rng(rng)
    base = np.asarray(base, dtype=float).reshape(3)
    n = int(stage)
    vigour = float(np.exp(rng.normal(0.0, 0.1)))
    height = vigour * (0.10 + 0.06 * (n - 4))
    radius = float(rng.uniform(0.008, 0.012))
    l_max = vigour * (0.55 + 0.07 * (n - 5))
    phi0 = rng.uniform(0.0, 360.0)
    rank = np.arange(n) / max(n - 1, 1)  # 0 bottom, 1 top
    heights = 0.03 + (height - 0.03) * rank**1.3
    bell = np.exp(-(((rank - 0.65) / 0.45) ** 2))
    lengths = l_max * (0.35 + 0.65 * bell) * rng.uniform(0.93, 1.07, n)
    jitter = np.clip(rng.normal(0.0, 10.0, n), -20.0, 20.0)
    if model is not None:
        srng = np.random.default_rng(shape_rng)
        plant_draws = srng.random(PLANT_DRAWS)
        n_whorl = _pick_int(plant_draws[1], model.whorl_leaves)
        leaf_draws = srng.random((n + n_whorl, LEAF_DRAWS))
        if model.stem_diameter_m is not None:
            thick = float(np.clip((n - 3) / 9.0, 0.0, 1.0))  # V3 thinnest, V12 thickest
            radius = 0.5 * _pick(0.6 * thick + 0.4 * plant_draws[0], model.stem_diameter_m)
    leaves = []
    for i in range(n):
        az = phi0 + 180.0 * i + jitter[i]
        r_at = radius * (1.0 - 0.55 * heights[i] / height)
        a = np.radians(az)
        origin = base + np.array([r_at * np.cos(a), r_at * np.sin(a), heights[i]])
        length = float(lengths[i])
        lp = LeafParams(
            origin=cast(tuple[float, float, float], tuple(float(x) for x in origin)),
            azimuth_deg=float(az % 360.0),
            length_m=length,
            max_width_m=float(length * np.clip(rng.normal(0.075, 0.01), 0.05, 0.10)),
            u_max=float(rng.uniform(0.55, 0.65)),
            base_width_frac=float(rng.uniform(0.3, 0.45)),
            theta0_deg=float(np.clip(50.0 - 30.0 * rank[i] + rng.normal(0.0, 4.0), 20.0, 50.0)),
            theta_tip_deg=float(150.0 - 55.0 * rank[i] + rng.normal(0.0, 8.0)),
            droop_power=float(rng.uniform(1.6, 2.6)),
            fold_deg=float(max(0.0, fold_deg + rng.uniform(-5.0, 5.0))),
            twist_deg=float(rng.uniform(-35.0, 35.0)),
            wave_amp_m=float(wave_amp_m * rng.uniform(0.5, 1.5)),
            wave_len_m=float(rng.uniform(0.035, 0.07)),
            wave_phase=float(rng.uniform(0.0, 2.0 * np.pi)),
        )
        leaves.append(lp if model is not None else _clear_soil(lp, base_z=float(base[2])))
    if model is None:
        return PlantGeometry(base=base, stage=n, stem_height_m=float(height), stem_radius_m=radius, leaves=leaves)
    plant = PlantGeometry(base=base, stage=n, stem_height_m=float(height), stem_radius_m=radius)
    return _shape_plant(plant, leaves, model, leaf_draws, n_whorl=n_whorl, l_max=float(l_max), phi0=float(phi0))


def _pick(r: float, rng_range: tuple[float, float]) -> float:
    """The uniform draw ``r`` in [0, 1) mapped onto ``(lo, hi)``."""
    return float(rng_range[0] + (rng_range[1] - rng_range[0]) * r)


def _pick_int(r: float, rng_range: tuple[int, int]) -> int:
    """The uniform draw ``r`` in [0, 1) mapped onto the integers ``lo..hi``."""
    lo, hi = int(rng_range[0]), int(rng_range[1])
    return min(hi, lo + int(r * (hi - lo + 1)))


def _shaped(lp: LeafParams, model: ShapeModel, d: np.ndarray, rank: float) -> LeafParams:
    """``lp`` with the fields the model sets drawn from ``d`` ((LEAF_DRAWS,) uniforms); ``rank`` 0 bottom, 1 top."""
    ch: dict = {}
    if model.widest_at is not None:
        ch["u_max"] = _pick(d[0], model.widest_at)
    if model.collar_width is not None:
        ch["base_width_frac"] = _pick(d[1], model.collar_width)
    if model.tip_shape is not None:
        ch["tip_shape"] = _pick(d[2], model.tip_shape)
    if model.tip_angle_deg is not None:
        # the upper half of the range for the bottom leaf, the lower half for the top one
        ch["theta_tip_deg"] = max(_pick(0.5 * d[3] + 0.5 * (1.0 - rank), model.tip_angle_deg), lp.theta0_deg + 5.0)
    if model.twist_deg is not None:
        ch["twist_deg"] = (1.0 if d[6] < 0.5 else -1.0) * _pick(d[5], model.twist_deg)
    if model.twist_centre is not None:
        ch["twist_centre"] = _pick(d[7], model.twist_centre)
        ch["twist_width"] = _pick(d[8], model.twist_width)
    if model.ruffle_amp_m is not None:
        ch["ruffle_amp_m"] = _pick(d[9], model.ruffle_amp_m)
        ch["ruffle_len_m"] = _pick(d[10], model.ruffle_wavelength_m)
        ch["ruffle_from"] = _pick(d[11], model.ruffle_from)
        ch["ruffle_phase"] = (float(2.0 * np.pi * d[12]), float(2.0 * np.pi * d[13]))
        ch["ruffle_len_ratio"] = float(0.9 + 0.2 * d[14])
    if model.width_asymmetry is not None:
        ch["width_asymmetry"] = (1.0 if d[16] < 0.5 else -1.0) * _pick(d[15], model.width_asymmetry)
    if model.fold_asymmetry_deg is not None:
        ch["fold_asymmetry_deg"] = (1.0 if d[18] < 0.5 else -1.0) * _pick(d[17], model.fold_asymmetry_deg)
    if model.curl_deg is not None:
        ch["curl_deg"] = _pick(d[19], model.curl_deg)
        ch["curl_width"] = _pick(d[20], model.curl_width)
    if model.midrib_ridge_m is not None:
        ch["ridge_m"] = _pick(d[21], model.midrib_ridge_m)
        ch["ridge_width_m"] = _pick(d[22], model.midrib_ridge_width_m)
    return replace(lp, **ch) if ch else lp


def tip_drop(lp: LeafParams, n: int = 401) -> tuple[float, float]:
    """Drop of the tip below the midrib's highest point and the midrib's lowest height, metres."""
    z = midrib_curve(lp, np.linspace(0.0, 1.0, n))[0][:, 2]
    return float(z.max() - z[-1]), float(z.min())


def arch_leaf(lp: LeafParams, drop_m: float, *, base_z: float, clearance_m: float = CLEARANCE_M) -> LeafParams:
    """Solve the droop power so the tip hangs ``drop_m`` below the arch top (less if the blade cannot).

    The drop falls as the power grows (the bend comes later); the power stays in
    [1, 12]. Where the tip would come closer than ``clearance_m`` to the stem
    foot's height, the drop is lessened until it does not (and, failing that,
    the tip angle as in today's generator).
    """
    z_rel = round(lp.origin[2] - base_z, 9)
    power, tip = _arch_solution(lp.theta0_deg, lp.theta_tip_deg, lp.length_m, z_rel, drop_m, clearance_m)
    return replace(lp, droop_power=power, theta_tip_deg=tip)


@lru_cache(maxsize=4096)
def _arch_solution(
    theta0: float, theta_tip: float, length: float, z_rel: float, drop_m: float, clearance_m: float
) -> tuple[float, float]:
    """(droop power, tip angle) of :func:`arch_leaf` for a midrib starting ``z_rel`` above the foot (cached)."""
    lp = LeafParams(origin=(0.0, 0.0, z_rel), theta0_deg=theta0, theta_tip_deg=theta_tip, length_m=length)

    def solve(target: float) -> LeafParams:
        lo, hi = 1.0, 12.0
        if tip_drop(replace(lp, droop_power=lo))[0] <= target:
            return replace(lp, droop_power=lo)
        if tip_drop(replace(lp, droop_power=hi))[0] >= target:
            return replace(lp, droop_power=hi)
        while hi - lo > 1e-6:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if tip_drop(replace(lp, droop_power=mid))[0] > target else (lo, mid)
        return replace(lp, droop_power=0.5 * (lo + hi))

    target = drop_m
    out = solve(target)
    for _ in range(8):
        low = tip_drop(out)[1] - clearance_m
        if low >= -1e-4 or target <= 0.0:
            break
        target = max(0.0, target + low - 1e-3)
        out = solve(target)
    out = _clear_soil(out, base_z=0.0, clearance_m=clearance_m)
    return out.droop_power, out.theta_tip_deg


def _sheaths(leaves: list[LeafParams], base_z: float, d: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    """(z0, z1, gap) of each blade's sheath: 1-1.5 internodes long, outside the younger sheaths it covers."""
    z1 = np.array([lp.origin[2] - base_z for lp in leaves])
    below = np.concatenate([[0.0], z1[:-1]])
    z0 = np.maximum(0.0, z1 - (1.0 + 0.5 * d[: len(leaves), 30]) * (z1 - below))
    gaps = [SHEATH_GAP_M * (1 + int(np.sum(z0[i + 1 :] < z1[i]))) for i in range(len(leaves))]
    return tuple((float(a), float(b), float(g)) for a, b, g in zip(z0, z1, gaps))


def _stem_radius_at(plant: PlantGeometry, z: float) -> float:
    return plant.stem_radius_m * (1.0 - 0.55 * min(max(z, 0.0), plant.stem_height_m) / plant.stem_height_m)


def _whorl_leaf(
    plant: PlantGeometry, k: int, n_whorl: int, model: ShapeModel, d: np.ndarray, *, l_max: float, phi0: float
):
    """The ``k``-th whorl leaf (the last one rolled, the others cupped), inserted at the stem top."""
    az = phi0 + 180.0 * (plant.stage + k) + 40.0 * (d[27] - 0.5)
    a = np.radians(az)
    r_top = _stem_radius_at(plant, plant.stem_height_m)
    origin = plant.base + np.array([r_top * np.cos(a), r_top * np.sin(a), plant.stem_height_m])
    length = l_max * _pick(d[25], model.whorl_length)
    rolled = k == n_whorl - 1
    theta0 = 2.0 + 8.0 * d[29]
    return LeafParams(
        origin=cast(tuple[float, float, float], tuple(float(x) for x in origin)),
        azimuth_deg=float(az % 360.0),
        length_m=float(length),
        max_width_m=float(length * (0.06 + 0.03 * d[28])),
        u_max=0.55,
        base_width_frac=0.5,
        theta0_deg=float(theta0),
        theta_tip_deg=float(theta0 + 3.0 + 22.0 * d[26]),
        droop_power=2.0,
        fold_deg=0.0,
        twist_deg=0.0,
        wave_amp_m=0.0,
        roll_deg=_pick(d[24], model.rolled_deg if rolled else model.cupped_deg),
        roll_spiral=0.25 if rolled else 0.0,
    )


def _shape_plant(
    plant: PlantGeometry,
    raw: list[LeafParams],
    model: ShapeModel,
    draws: np.ndarray,
    *,
    n_whorl: int,
    l_max: float,
    phi0: float,
) -> PlantGeometry:
    """Apply a shape model to the raw (undrooped) blades of today's draws; add whorl leaves, sheaths, resting."""
    base_z = float(plant.base[2])
    rank = np.arange(len(raw)) / max(len(raw) - 1, 1)
    leaves = [_shaped(lp, model, draws[i], float(rank[i])) for i, lp in enumerate(raw)]
    sheaths: tuple[tuple[float, float, float], ...] = ()
    if model.sheaths and leaves:
        sheaths = _sheaths(leaves, base_z, draws)
        moved = []
        for lp, (_, z1, gap) in zip(leaves, sheaths):
            a = np.radians(lp.azimuth_deg)
            r = _stem_radius_at(plant, z1) + gap
            o = plant.base + np.array([r * np.cos(a), r * np.sin(a), z1])
            moved.append(replace(lp, origin=cast(tuple[float, float, float], tuple(float(x) for x in o))))
        leaves = moved
    out = []
    for i, lp in enumerate(leaves):
        if model.tip_drop_m is not None and lp.theta_tip_deg >= 120.0:
            out.append(arch_leaf(lp, _pick(draws[i, 4], model.tip_drop_m), base_z=base_z))
        else:
            out.append(_clear_soil(lp, base_z=base_z))
    resting: dict[int, int] = {}
    for i in range(2, len(out)):
        if draws[i, 23] < model.resting_share:
            bent = _rest_on(out[i], out[i - 2], base=plant.base)
            if bent is not None:
                out[i] = bent
                resting[i] = i - 2
    n = len(out)
    out += [_whorl_leaf(plant, k, n_whorl, model, draws[n + k], l_max=l_max, phi0=phi0) for k in range(n_whorl)]
    return replace(plant, leaves=out, whorl_leaves=n_whorl, sheaths=sheaths, resting_on=resting)


def _rest_on(upper: LeafParams, lower: LeafParams, *, base: np.ndarray) -> LeafParams | None:
    """``upper`` bent down about its collar until it comes within ``REST_GAP_M`` of ``lower``.

    None when it touches already, or cannot reach ``lower`` within
    ``REST_MAX_DEG`` without its midrib coming closer than the clearance to the
    stem foot's height (``base``, the stem foot). See :func:`_rest_bend`.
    """

    def rel(lp: LeafParams) -> LeafParams:  # the same blade with the foot at the origin (rounded: a cache key)
        o = np.round(np.asarray(lp.origin) - base, 9)
        return replace(lp, origin=cast(tuple[float, float, float], tuple(float(x) for x in o)))

    delta = _rest_bend(rel(upper), rel(lower))
    return None if delta is None else _bent(upper, delta)


def _bent(lp: LeafParams, delta: float) -> LeafParams:
    """``lp`` turned down about its collar by ``delta`` degrees (insertion and tip angle)."""
    return replace(lp, theta0_deg=lp.theta0_deg + delta, theta_tip_deg=lp.theta_tip_deg + delta)


@lru_cache(maxsize=1024)
def _rest_bend(upper: LeafParams, lower: LeafParams) -> float | None:
    """Smallest bend (degrees) bringing ``upper`` within ``REST_GAP_M`` of ``lower`` (foot at the origin).

    Adding the bend to the insertion and tip angles turns the whole blade
    rigidly about the horizontal axis through its collar, across its azimuth;
    the search turns the upper truth mesh's vertices so. A bend counts as
    touching when a vertex lies within the gap of the lower truth mesh or an
    edge crosses it. Bisection to 0.01 deg on every other row and column of
    the mesh, then stepped back (0.01 deg, doubling) until the whole rebuilt
    bent blade does not touch either; bends that
    take the midrib closer than the clearance to the foot's height are not
    tried. Cached: a scene builds each plant more than once.
    """
    import open3d as o3d

    from laiflow.synth.surfaces import grid_size

    def grid_of(lp: LeafParams) -> np.ndarray:
        return leaf_surface(lp, *grid_size(lp))[0]

    def edge_of(g: np.ndarray) -> float:
        return max(float(np.linalg.norm(np.diff(g, axis=a), axis=2).max()) for a in (0, 1))

    low = grid_of(lower)
    low_pts = low.reshape(-1, 3)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(low_pts.astype(np.float32)),  # type: ignore[call-overload]
        o3d.core.Tensor(grid_triangles(low.shape[0] - 1, low.shape[1] - 1).astype(np.uint32)),  # type: ignore[call-overload]
    )
    up_grid = grid_of(upper)
    reach = REST_GAP_M + edge_of(low) + edge_of(up_grid)
    # Cells of side `reach` next to a lower vertex: only upper vertices in them can be within reach.
    corner = low_pts.min(axis=0) - 2.0 * reach
    dims = np.ceil((low_pts.max(axis=0) + 2.0 * reach - corner) / reach).astype(np.int64) + 1
    cells = np.floor((low_pts - corner) / reach).astype(np.int64)
    shifts = np.stack(np.meshgrid(*([np.arange(-1, 2)] * 3), indexing="ij"), -1).reshape(-1, 3)
    around = (cells[:, None, :] + shifts[None]).reshape(-1, 3)
    near_cells = np.unique((around[:, 0] * dims[1] + around[:, 1]) * dims[2] + around[:, 2])
    az = np.radians(upper.azimuth_deg)
    axis = np.array([-np.sin(az), np.cos(az), 0.0])
    pivot = np.asarray(upper.origin, dtype=float)
    kx = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])

    def turned(delta: float) -> np.ndarray:
        a = np.radians(delta)
        rot = np.eye(3) + np.sin(a) * kx + (1.0 - np.cos(a)) * kx @ kx
        return (up_grid - pivot) @ rot.T + pivot

    def touches(g: np.ndarray) -> bool:
        pts = g.reshape(-1, 3)
        ijk = np.floor((pts - corner) / reach).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < dims), axis=1)
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        pos = np.minimum(np.searchsorted(near_cells, key), len(near_cells) - 1)
        near = np.flatnonzero(inside & (near_cells[pos] == key))
        if not len(near):
            return False
        dist = np.full(len(pts), np.inf)
        dist[near] = scene.compute_distance(o3d.core.Tensor(pts[near].astype(np.float32))).numpy()  # type: ignore[call-overload]
        if dist[near].min() < REST_GAP_M:
            return True
        # An edge can only cross the lower mesh if its ends' distances to it add up to less than its length.
        d = dist.reshape(g.shape[:2])
        cand_a, cand_b = [], []
        for sl_a, sl_b in (((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
                           ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):  # fmt: skip
            ga, gb = g[sl_a], g[sl_b]
            ln = np.linalg.norm(gb - ga, axis=-1)
            ok = (d[sl_a] + d[sl_b] <= ln) & (ln > 1e-9)
            cand_a.append(ga[ok])
            cand_b.append(gb[ok])
        a, b = np.concatenate(cand_a), np.concatenate(cand_b)
        if not len(a):
            return False
        ln = np.linalg.norm(b - a, axis=1)
        rays = np.concatenate([a, (b - a) / ln[:, None]], axis=1).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()  # type: ignore[call-overload]
        return bool(np.any(t <= ln))

    def too_low(delta: float) -> bool:
        return tip_drop(_bent(upper, delta))[1] < CLEARANCE_M

    top = REST_MAX_DEG
    if too_low(top):  # the largest bend the soil allows
        if too_low(0.0):
            return None
        lo, hi = 0.0, top
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if too_low(mid) else (mid, hi)
        top = lo
    if touches(up_grid[::2, ::2]) or not touches(turned(top)[::2, ::2]):
        return None
    lo, hi = 0.0, top
    while hi - lo > 0.01:  # on every other row and column (the step back below checks the whole mesh)
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if touches(turned(mid)[::2, ::2]) else (mid, hi)
    step = 0.01
    while lo > 0.0 and touches(grid_of(_bent(upper, lo))):
        lo = max(0.0, lo - step)
        step *= 2.0
    return float(lo) if lo > 0.0 else None


def _clear_soil(lp: LeafParams, *, base_z: float, clearance_m: float = CLEARANCE_M) -> LeafParams:
    """Lessen the droop of a blade until its midrib stays ``clearance_m`` above the stem foot."""
    u = np.linspace(0.0, 1.0, 101)
    while lp.theta_tip_deg > lp.theta0_deg + 5.0:
        if midrib_curve(lp, u)[0][:, 2].min() >= base_z + clearance_m:
            break
        lp = replace(lp, theta_tip_deg=lp.theta_tip_deg - 5.0)
    return lp


def stem_mesh(
    plant: PlantGeometry, *, n_around: int = 24, n_along: int = 24, below_m: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated stem: a truncated cone closed by a pointed whorl.

    Parameters
    ----------
    plant : PlantGeometry
    n_around, n_along : int, optional
        Facets around and along the stem.
    below_m : float, optional
        How far the stem reaches below the soil surface (hides the seam on rough soil).

    Returns
    -------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int32
    """
    h, r0 = plant.stem_height_m, plant.stem_radius_m
    z = np.linspace(-below_m, h, n_along + 1)
    r = r0 * (1.0 - 0.55 * np.clip(z, 0.0, None) / h)
    a = np.linspace(0.0, 2.0 * np.pi, n_around + 1)  # seam duplicated, closed below
    ca, sa = np.cos(a), np.sin(a)
    ring = np.stack(
        [r[:, None] * ca[None, :], r[:, None] * sa[None, :], np.broadcast_to(z[:, None], (n_along + 1, n_around + 1))],
        axis=-1,
    )
    tris = grid_triangles(n_along, n_around)
    apex = np.array([[0.0, 0.0, h + 2.5 * r[-1] + 0.02]])
    verts = np.concatenate([ring.reshape(-1, 3), apex])
    top = n_along * (n_around + 1) + np.arange(n_around)
    cone = np.stack([top, top + 1, np.full(n_around, len(verts) - 1)], axis=1)
    return verts + plant.base, np.concatenate([tris, cone]).astype(np.int32)


def sheath_meshes(plant: PlantGeometry, *, n_around: int = 24, n_along: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated leaf sheaths: open sleeves following the stem's taper, ``gap`` outside it.

    Returns
    -------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int32
    """
    verts, tris, off = [], [], 0
    a = np.linspace(0.0, 2.0 * np.pi, n_around + 1)
    for z0, z1, gap in plant.sheaths:
        z = np.linspace(z0, z1, n_along + 1)
        r = np.array([_stem_radius_at(plant, zz) for zz in z]) + gap
        ring = np.stack(
            [r[:, None] * np.cos(a)[None], r[:, None] * np.sin(a)[None], np.broadcast_to(z[:, None], (len(z), len(a)))],
            axis=-1,
        )
        verts.append(ring.reshape(-1, 3) + plant.base)
        tris.append(grid_triangles(n_along, n_around) + off)
        off += ring.shape[0] * ring.shape[1]
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    return np.concatenate(verts), np.concatenate(tris).astype(np.int32)


def plant_reach(plant: PlantGeometry, *, n_u: int = 60, n_v: int = 8) -> float:
    """Largest horizontal distance of any leaf point from the stem axis, metres."""
    reach = plant.stem_radius_m
    for lp in plant.leaves:
        v, _, _ = leaf_surface(lp, n_u, n_v)
        reach = max(reach, float(np.hypot(v[..., 0] - plant.base[0], v[..., 1] - plant.base[1]).max()))
    return reach
