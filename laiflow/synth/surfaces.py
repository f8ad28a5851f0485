"""All surfaces of a scene in one triangle soup with per-triangle labels.

A :class:`SurfaceSet` is what the virtual cameras see: soil, stems and leaf
blades, each triangle tagged with its class, leaf and plant, each vertex with
its position on the blade (arc length ``s``, signed lateral distance ``lat``,
relative position ``u``) so hits can be tested against textureless holes and
coloured.

Leaf truth (area, midrib length, maximum width) is measured on the blade's
own mesh, :func:`grid_size` quads: today's blades 240 x 32 (against a 4x
finer mesh: area within 0.02 %, midrib 0.001 %, width 0.13 %). Shape-model
blades get more rows for ruffles and concentrated twists and 48 quads across
for strong curls and ridges and rolls (samples denser at a curled margin and
a midrib ridge either way). Against a 4x finer mesh, at
the models' extremes (0.9 m x 9 cm blades, tip at 170 deg):

============================================  ========  =========  ========
blade                                         area      midrib     width
============================================  ========  =========  ========
ruffles 10 mm at 3 cm (552 x 32)              +0.009 %  -0.0002 %  -0.013 %
margin curl 150 deg over 10 % (240 x 48)      -0.037 %  -0.0013 %  -0.036 %
full twist, tanh width 0.08 (432 x 32)        -0.003 %  -0.0004 %  -0.001 %
blunt, asymmetric 0.2, ridge 3 mm (240 x 48)  -0.026 %  -0.0013 %  -0.021 %
rolled 560 deg (truth: unrolled, 240 x 32)    -0.003 %  -0.0013 %  -0.000 %
all of them but the roll (552 x 48)           -0.067 %  -0.0003 %  -0.221 %
============================================  ========  =========  ========

The width error of ruffled blades is the widest row falling between two
rows. A rolled blade's own surface has 0.1-1.7 % more area than its unrolled
truth (more the more its midrib bends: the outer layers stretch); cupped
0.5 %.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from laiflow.cloud import PointClass
from laiflow.synth.leaf import (
    LeafParams,
    blade_half_widths,
    grid_triangles,
    leaf_surface,
    leaf_truth,
    mesh_triangle_areas,
    twist_fraction,
    unrolled,
    width_profile,
)

__all__ = [
    "LEAF_NU",
    "LEAF_NV",
    "Hole",
    "SurfaceBuilder",
    "SurfaceSet",
    "draw_holes",
    "grid_size",
    "leaf_grid",
    "leaf_truth_of",
]

#: Quads along and across each leaf blade (truth and rendering share this mesh).
LEAF_NU, LEAF_NV = 240, 32
#: Shape-model blades: rows per ruffle wavelength, largest twist per row (deg), quads
#: across a curled, ridged or rolled blade, most rows along (see :func:`grid_size`).
ROWS_PER_RUFFLE, TWIST_PER_ROW_DEG, NV_DETAILED, NU_CAP = 16, 6.0, 48, 2400
#: Curls and ridges up to these keep 32 quads across (area and width within 0.02 % of a
#: converged mesh with the denser samples of the curl and the ridge); larger ones get NV_DETAILED.
DETAIL_CURL_DEG, DETAIL_RIDGE_M = 60.0, 0.0015


def grid_size(lp: LeafParams) -> tuple[int, int]:
    """Quads along and across the truth mesh of a blade.

    Today's blades (``lp.plain``) get ``LEAF_NU x LEAF_NV``. A shape-model blade
    gets at least that, more rows where ruffles (``ROWS_PER_RUFFLE`` rows per
    wavelength) or a concentrated twist (at most ``TWIST_PER_ROW_DEG`` per row)
    need them, and ``NV_DETAILED`` quads across when its margins curl by
    more than ``DETAIL_CURL_DEG``, its midrib ridge is higher than
    ``DETAIL_RIDGE_M`` or it is rolled or cupped; both multiples of 4.
    """
    if lp.plain:
        return LEAF_NU, LEAF_NV
    n_u, n_v = LEAF_NU, LEAF_NV
    du_dt = 1.15  # largest row spacing of leaf_surface's u grid, relative to uniform
    if lp.ruffle_amp_m:
        lam = lp.ruffle_len_m * min(1.0, lp.ruffle_len_ratio)
        n_u = max(n_u, int(np.ceil(ROWS_PER_RUFFLE * du_dt * lp.length_m / lam)))
    if lp.twist_deg:
        u = np.linspace(0.0, 1.0, 2001)
        rate = float(np.abs(np.gradient(twist_fraction(lp, u), u)).max() * abs(lp.twist_deg))
        n_u = max(n_u, int(np.ceil(du_dt * rate / TWIST_PER_ROW_DEG)))
    if lp.curl_deg > DETAIL_CURL_DEG or lp.roll_deg or abs(lp.ridge_m) > DETAIL_RIDGE_M:
        n_v = max(n_v, NV_DETAILED)
    n_u = min(NU_CAP, n_u)
    return -(-n_u // 4) * 4, -(-n_v // 4) * 4


def leaf_truth_of(lp: LeafParams) -> dict[str, float]:
    """:func:`leaf_truth` of a blade on its :func:`grid_size` mesh.

    A rolled or cupped blade's truth is that of the same blade unrolled
    (:func:`laiflow.synth.leaf.unrolled`): the area a leaf-area meter reads
    after unrolling it, the width across the flattened blade.
    """
    src = unrolled(lp) if lp.roll_deg else lp
    return leaf_truth(leaf_surface(src, *grid_size(src))[0])


@dataclass(frozen=True)
class Hole:
    """An elliptical textureless patch on a leaf, in blade coordinates (metres)."""

    leaf_id: int
    s0: float
    lat0: float
    a: float
    b: float
    angle: float

    def contains(self, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """Boolean mask of blade points ``(s, lat)`` inside the ellipse."""
        c, si = np.cos(self.angle), np.sin(self.angle)
        ds, dl = s - self.s0, lat - self.lat0
        return ((c * ds + si * dl) / self.a) ** 2 + ((-si * ds + c * dl) / self.b) ** 2 <= 1.0


@dataclass
class SurfaceSet:
    """Triangles of a scene, metres.

    Attributes
    ----------
    vertices : (V, 3) ndarray of float64
    triangles : (T, 3) ndarray of int64
    cls, leaf_id, plant_id : (T,) ndarray
        Per-triangle labels (uint8 PointClass, int32, int32; -1 = none).
    vparam : (V, 3) ndarray of float
        ``(s_m, lat_m, u)`` on leaf blades, zero elsewhere.
    color : (T, 3) ndarray of float
        Base colour of each triangle, 0-1.
    tip_color : (T, 3) ndarray of float
        Colour toward which leaf triangles fade at the tip (``u = 1``).
    holes : list of Hole
    """

    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    cls: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))
    leaf_id: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    plant_id: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    vparam: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    color: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tip_color: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    holes: list[Hole] = field(default_factory=list)

    def subset(self, mask: np.ndarray) -> SurfaceSet:
        """The triangles selected by ``mask`` ((T,) bool), sharing this set's vertices."""
        return SurfaceSet(
            self.vertices,
            self.triangles[mask],
            self.cls[mask],
            self.leaf_id[mask],
            self.plant_id[mask],
            self.vparam,
            self.color[mask],
            self.tip_color[mask],
            list(self.holes),
        )

    def in_hole(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Whether surface points fall in a textureless hole.

        Parameters
        ----------
        tri : (M,) ndarray of int
            Triangle of each point.
        bary : (M, 2) ndarray of float
            Barycentric ``(b1, b2)``: point = (1-b1-b2) p0 + b1 p1 + b2 p2.
        """
        out = np.zeros(len(tri), dtype=bool)
        if not self.holes:
            return out
        lid_all = self.leaf_id[tri]
        cand = np.flatnonzero(np.isin(lid_all, [h.leaf_id for h in self.holes]))
        prm = self.interp_param(tri[cand], bary[cand])
        order = np.argsort(lid_all[cand], kind="stable")
        ends = np.searchsorted(lid_all[cand][order], [[h.leaf_id, h.leaf_id + 1] for h in self.holes])
        for h, (a, b) in zip(self.holes, ends):
            sel = order[a:b]
            out[cand[sel]] |= h.contains(prm[sel, 0], prm[sel, 1])
        return out

    def interp_param(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """(M, 3) blade parameters ``(s, lat, u)`` at barycentric points of triangles ``tri``."""
        vp = self.vparam[self.triangles[tri]]
        b1, b2 = bary[:, :1], bary[:, 1:2]
        return (1.0 - b1 - b2) * vp[:, 0] + b1 * vp[:, 1] + b2 * vp[:, 2]

    def areas(self) -> np.ndarray:
        """(T,) triangle areas, m^2."""
        return mesh_triangle_areas(self.vertices, self.triangles)


class SurfaceBuilder:
    """Collects meshes, then :meth:`build` concatenates them into a :class:`SurfaceSet`."""

    def __init__(self) -> None:
        self._parts: list[tuple] = []
        self._n_vertices = 0
        self.holes: list[Hole] = []
        self.leaf_grids: dict[int, tuple[int, int, int]] = {}

    def add(
        self,
        vertices: np.ndarray,
        triangles: np.ndarray,
        *,
        cls: int,
        leaf_id: int = -1,
        plant_id: int = -1,
        color=(0.5, 0.5, 0.5),
        tip_color=None,
        vparam: np.ndarray | None = None,
    ) -> None:
        """Append one mesh with uniform labels (``vertices`` (V, 3) metres, ``triangles`` (T, 3))."""
        v = np.asarray(vertices, dtype=float).reshape(-1, 3)
        t = np.asarray(triangles, dtype=np.int64) + self._n_vertices
        n = len(t)
        vp = np.zeros((len(v), 3)) if vparam is None else np.asarray(vparam, float).reshape(-1, 3)
        col = np.broadcast_to(np.asarray(color, float), (n, 3))
        tip = col if tip_color is None else np.broadcast_to(np.asarray(tip_color, float), (n, 3))
        self._parts.append(
            (
                v,
                t,
                np.full(n, cls, np.uint8),
                np.full(n, leaf_id, np.int32),
                np.full(n, plant_id, np.int32),
                vp,
                col,
                tip,
            )
        )
        self._n_vertices += len(v)

    def add_leaf(self, lp: LeafParams, *, leaf_id: int, plant_id: int, color, tip_color) -> dict:
        """Append a blade meshed at the truth resolution; return its truth (:func:`leaf_truth_of`).

        The mesh's grid size is kept in ``leaf_grids[leaf_id]`` as ``(first triangle, n_u, n_v)``.
        """
        n_u, n_v = grid_size(lp)
        verts, s, lat = leaf_surface(lp, n_u, n_v)
        vparam = np.stack([s, lat, s / lp.length_m], axis=-1)
        self.leaf_grids[leaf_id] = (sum(len(part[1]) for part in self._parts), n_u, n_v)
        self.add(
            verts,
            grid_triangles(n_u, n_v),
            cls=PointClass.LEAF,
            leaf_id=leaf_id,
            plant_id=plant_id,
            color=color,
            tip_color=tip_color,
            vparam=vparam,
        )
        return leaf_truth_of(lp) if lp.roll_deg else leaf_truth(verts)

    def build(self) -> SurfaceSet:
        """The collected meshes as one :class:`SurfaceSet`."""
        if not self._parts:
            return SurfaceSet(holes=list(self.holes))
        cols = [np.concatenate(c) for c in zip(*self._parts)]
        return cast(Any, SurfaceSet)(*cols, holes=list(self.holes))


def leaf_grid(lp: LeafParams) -> np.ndarray:
    """The truth-resolution vertex grid of a blade, ``(n_u + 1, n_v + 1, 3)`` metres (:func:`grid_size`)."""
    return leaf_surface(lp, *grid_size(lp))[0]


def draw_holes(
    leaves: list[tuple[int, LeafParams]],
    *,
    fraction: float,
    rng: np.random.Generator | int | None = None,
    count: tuple[int, int] = (1, 3),
    along_m: tuple[float, float] = (0.01, 0.04),
    across: tuple[float, float] = (0.2, 0.45),
) -> list[Hole]:
    """Draw textureless holes on a share ``fraction`` of the leaves.

    Each chosen leaf gets ``count`` (inclusive range, default 1-3) ellipses
    with semi-axes ``along_m`` (default 1-4 cm) along and ``across`` (default
    0.2-0.45) of the local half-width across, centred inside the blade.
    """
    rng = np.random.default_rng(rng)
    holes: list[Hole] = []
    for leaf_id, lp in leaves:
        if rng.random() >= fraction:
            continue
        for _ in range(int(rng.integers(count[0], count[1] + 1))):
            u0 = rng.uniform(0.15, 0.85)
            if lp.plain:
                half = (
                    0.5
                    * lp.max_width_m
                    * float(width_profile(np.array([u0]), u_max=lp.u_max, base_frac=lp.base_width_frac)[0])
                )
            else:  # the narrower half, so the hole stays on the blade
                half = float(min(w[0] for w in blade_half_widths(lp, np.array([u0]))))
            holes.append(
                Hole(
                    leaf_id=leaf_id,
                    s0=u0 * lp.length_m,
                    lat0=rng.uniform(-0.5, 0.5) * half,
                    a=rng.uniform(*along_m),
                    b=rng.uniform(*across) * half,
                    angle=rng.uniform(-0.2, 0.2),
                )
            )
    return holes
