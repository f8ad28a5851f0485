"""A maize plant at a vegetative stage V5-V10: tapered stem plus leaf blades.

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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np

from laiflow.synth.leaf import LeafParams, grid_triangles, leaf_surface, midrib_curve

__all__ = ["PlantGeometry", "make_plant", "plant_reach", "stem_mesh"]

logger = logging.getLogger(__name__)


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
        Blades from the lowest to the highest.
    """

    base: np.ndarray
    stage: int
    stem_height_m: float
    stem_radius_m: float
    leaves: list[LeafParams] = field(default_factory=list)


def make_plant(
    base: np.ndarray,
    *,
    stage: int,
    rng: np.random.Generator | np.random.SeedSequence | int | None = None,
    fold_deg: float = 15.0,
    wave_amp_m: float = 0.003,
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
        leaves.append(_clear_soil(lp, base_z=float(base[2])))
    return PlantGeometry(base=base, stage=n, stem_height_m=float(height), stem_radius_m=radius, leaves=leaves)


def _clear_soil(lp: LeafParams, *, base_z: float, clearance_m: float = 0.04) -> LeafParams:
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


def plant_reach(plant: PlantGeometry, *, n_u: int = 60, n_v: int = 8) -> float:
    """Largest horizontal distance of any leaf point from the stem axis, metres."""
    reach = plant.stem_radius_m
    for lp in plant.leaves:
        v, _, _ = leaf_surface(lp, n_u, n_v)
        reach = max(reach, float(np.hypot(v[..., 0] - plant.base[0], v[..., 1] - plant.base[1]).max()))
    return reach
