"""Potted plants: one pot per plant, standing on a floor or a table (metres, z up).

The pots' soil surfaces lie at z ~ 0 (each a rough disc whose mean is 0),
so heights above the soil read as in a field. A pot is a wall (a cylinder or
truncated cone) with a rim: a lip ``lip_m`` thick standing ``rim_m`` above the
soil and a band ``lip_height_m`` deep outside; the wall runs down to the pot's
foot ``depth_m`` below the soil, where the floor (a plane) or the table (a top
``table_margin_m`` beyond the pots with a ``TABLE_THICKNESS_M`` edge) is. All of
it is ground (class 0) in the labels. One pot size and stand per scene, drawn
from the ranges below with the scene's ``setting`` stream.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from laiflow.synth.leaf import grid_triangles
from laiflow.synth.soil import make_soil

__all__ = [
    "POT_DEPTH_M",
    "POT_RADIUS_M",
    "PotGeometry",
    "draw_pot",
    "pot_meshes",
    "pot_soil",
    "spread_for_pots",
    "stand_mesh",
]

#: Inner radius of the rim, metres (pots of 14-26 cm).
POT_RADIUS_M = (0.07, 0.13)
#: Depth from the soil surface to the pot's foot, metres.
POT_DEPTH_M = (0.14, 0.30)
#: Foot radius relative to the rim radius (1: a cylinder).
POT_TAPER = (0.70, 1.00)
#: Height of the rim above the soil, its radial thickness and the depth of its outer band, metres.
RIM_ABOVE_SOIL_M = (0.01, 0.03)
LIP_M = (0.004, 0.010)
LIP_HEIGHT_M = (0.01, 0.03)
#: Share of scenes whose pots stand on a table (the others on a floor).
TABLE_SHARE = 0.5
#: How far the table top reaches beyond the pots, and its edge's thickness, metres.
TABLE_MARGIN_M = (0.05, 0.25)
TABLE_THICKNESS_M = 0.03
#: Smallest gap between neighbouring pots' rims, metres.
POT_GAP_M = 0.02
#: PotGeometry colours (black plastic, terracotta, grey) and stand colours (concrete floor; wood, white table).
POT_COLOURS = ((0.08, 0.08, 0.08), (0.70, 0.38, 0.24), (0.45, 0.45, 0.47))
FLOOR_COLOUR, TABLE_COLOURS = (0.55, 0.55, 0.52), ((0.62, 0.48, 0.32), (0.85, 0.85, 0.82))


@dataclass(frozen=True)
class PotGeometry:
    """One scene's pot model (every pot of the scene alike), metres."""

    radius_m: float
    depth_m: float
    foot_radius_m: float
    rim_m: float
    lip_m: float
    lip_height_m: float
    stand: str
    table_margin_m: float
    color: tuple[float, float, float]
    stand_color: tuple[float, float, float]

    @property
    def outer_radius_m(self) -> float:
        """Radius over the lip."""
        return self.radius_m + self.lip_m

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["color"], d["stand_color"] = list(self.color), list(self.stand_color)
        d["floor_z_m"] = -self.depth_m
        return d


def draw_pot(rng: np.random.Generator) -> PotGeometry:
    """Draw a scene's pot from the module's ranges."""
    d = rng.random(10)

    def pick(r: float, lo_hi: tuple[float, float]) -> float:
        return float(lo_hi[0] + (lo_hi[1] - lo_hi[0]) * r)

    radius = pick(d[0], POT_RADIUS_M)
    table = bool(d[6] < TABLE_SHARE)
    return PotGeometry(
        radius_m=radius,
        depth_m=pick(d[1], POT_DEPTH_M),
        foot_radius_m=radius * pick(d[2], POT_TAPER),
        rim_m=pick(d[3], RIM_ABOVE_SOIL_M),
        lip_m=pick(d[4], LIP_M),
        lip_height_m=pick(d[5], LIP_HEIGHT_M),
        stand="table" if table else "floor",
        table_margin_m=pick(d[7], TABLE_MARGIN_M),
        color=POT_COLOURS[min(2, int(3 * d[8]))],
        stand_color=TABLE_COLOURS[min(1, int(2 * d[9]))] if table else FLOOR_COLOUR,
    )


def spread_for_pots(xy: np.ndarray, pot: PotGeometry) -> np.ndarray:
    """Plant positions ((P, 2) metres) scaled about their centre so no two pots come closer than ``POT_GAP_M``."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return xy.copy()
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    dmin = float(d[np.triu_indices(len(xy), 1)].min())
    need = 2.0 * pot.outer_radius_m + POT_GAP_M
    if dmin >= need:
        return xy.copy()
    c = 0.5 * (xy.min(0) + xy.max(0))
    return c + (xy - c) * (need / max(dmin, 1e-9))


def _ring_band(r0: float, z0: float, r1: float, z1: float, n_around: int = 64, n_along: int = 2) -> tuple:
    """A surface of revolution between circles (r0, z0) and (r1, z1): cylinder, cone or annulus."""
    a = np.linspace(0.0, 2.0 * np.pi, n_around + 1)
    f = np.linspace(0.0, 1.0, n_along + 1)[:, None]
    r, z = r0 + (r1 - r0) * f, z0 + (z1 - z0) * f
    v = np.stack([r * np.cos(a)[None], r * np.sin(a)[None], np.broadcast_to(z, (len(f), len(a)))], axis=-1)
    return v.reshape(-1, 3), grid_triangles(n_along, n_around)


def pot_meshes(pot: PotGeometry, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pot around a plant at ``centre`` ((2,) metres): inner wall above the soil, rim, outer wall.

    Returns
    -------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int32
    """
    r, lip, top = pot.radius_m, pot.lip_m, pot.rim_m
    wall = r + 0.4 * lip  # outer wall radius under the lip
    band_low = top - pot.lip_height_m
    parts = [
        _ring_band(r, -0.02, r, top),  # inner wall (its part below the soil is hidden)
        _ring_band(r, top, r + lip, top, n_along=1),  # rim top
        _ring_band(r + lip, top, r + lip, band_low, n_along=1),  # lip band
        _ring_band(r + lip, band_low, wall, band_low, n_along=1),  # under the lip
        _ring_band(wall, band_low, pot.foot_radius_m + 0.4 * lip, -pot.depth_m, n_along=8),  # outer wall
    ]
    verts, tris, off = [], [], 0
    for v, t in parts:
        verts.append(v)
        tris.append(t + off)
        off += len(v)
    shift = np.array([centre[0], centre[1], 0.0])
    return np.concatenate(verts) + shift, np.concatenate(tris).astype(np.int32)


def pot_soil(
    pot: PotGeometry, centre: np.ndarray, *, rng: np.random.Generator, roughness_m: float, cell_m: float = 0.01
) -> tuple[np.ndarray, np.ndarray, float]:
    """The rough soil disc inside a pot (a polar mesh) and its height at ``centre``.

    Heights come from :func:`laiflow.synth.soil.make_soil` on the pot's square
    (mean 0, standard deviation ``roughness_m``).

    Returns
    -------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int32
    foot_z : float
        Soil height at ``centre``, metres.
    """
    c = np.asarray(centre, dtype=float)
    r = pot.radius_m
    soil = make_soil(c - r, c + r, rng=rng, roughness_m=roughness_m, cell_m=cell_m)
    n_r = max(2, int(np.ceil(r / cell_m)))
    n_a = 64
    rad = np.linspace(0.0, r, n_r + 1)[1:]
    a = np.linspace(0.0, 2.0 * np.pi, n_a + 1)[:-1]
    ring_xy = np.stack([rad[:, None] * np.cos(a)[None], rad[:, None] * np.sin(a)[None]], axis=-1).reshape(-1, 2)
    xy = np.concatenate([[[0.0, 0.0]], ring_xy]) + c
    z = soil.height(xy)
    verts = np.concatenate([xy, z[:, None]], axis=1)
    tris = []
    k = np.arange(n_a)
    tris.append(np.stack([np.zeros(n_a, int), 1 + k, 1 + (k + 1) % n_a], 1))  # centre fan
    for i in range(n_r - 1):
        a0, a1 = 1 + i * n_a + k, 1 + i * n_a + (k + 1) % n_a
        b0, b1 = a0 + n_a, a1 + n_a
        tris += [np.stack([a0, b0, a1], 1), np.stack([a1, b0, b1], 1)]
    return verts, np.concatenate(tris).astype(np.int32), float(soil.height(c[None])[0])


def stand_mesh(pot: PotGeometry, lo: np.ndarray, hi: np.ndarray, *, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """What the pots stand on, at ``z = -depth_m``.

    A floor spans the rectangle ``lo - margin_m`` .. ``hi + margin_m`` ((2,)
    metres, usually the plants' footprint); a table top spans the pots
    (``lo``/``hi`` grown by the pot radius and ``table_margin_m``) and has a
    vertical edge ``TABLE_THICKNESS_M`` deep.

    Returns
    -------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int32
    """
    z = -pot.depth_m
    if pot.stand == "floor":
        a, b = np.asarray(lo) - margin_m, np.asarray(hi) + margin_m
        edge = []
    else:
        grow = pot.outer_radius_m + pot.table_margin_m
        a, b = np.asarray(lo) - grow, np.asarray(hi) + grow
        edge = [0]
    n = 8
    gx, gy = np.meshgrid(np.linspace(a[0], b[0], n + 1), np.linspace(a[1], b[1], n + 1), indexing="ij")
    verts = [np.stack([gx, gy, np.full_like(gx, z)], -1).reshape(-1, 3)]
    tris = [grid_triangles(n, n)]
    if edge:
        corners = np.array([[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]], [a[0], a[1]]])
        top = np.concatenate([corners, np.full((5, 1), z)], 1)
        bottom = np.concatenate([corners, np.full((5, 1), z - TABLE_THICKNESS_M)], 1)
        verts.append(np.concatenate([top, bottom]))
        tris.append(grid_triangles(1, 4) + len(verts[0]))
    return np.concatenate(verts), np.concatenate(tris).astype(np.int32)
