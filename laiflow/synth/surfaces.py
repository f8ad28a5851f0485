"""All surfaces of a scene in one triangle soup with per-triangle labels.

A :class:`SurfaceSet` is what the virtual cameras see: soil, stems and leaf
blades, each triangle tagged with its class, leaf and plant, each vertex with
its position on the blade (arc length ``s``, signed lateral distance ``lat``,
relative position ``u``) so hits can be tested against textureless holes and
coloured.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from laiflow.cloud import PointClass
from laiflow.synth.leaf import LeafParams, grid_triangles, leaf_surface, leaf_truth, mesh_triangle_areas, width_profile

__all__ = ["LEAF_NU", "LEAF_NV", "Hole", "SurfaceBuilder", "SurfaceSet", "draw_holes", "leaf_grid"]

#: Quads along and across each leaf blade (truth and rendering share this mesh).
LEAF_NU, LEAF_NV = 240, 32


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
        """Append a blade meshed at the truth resolution; return its :func:`leaf_truth`."""
        verts, s, lat = leaf_surface(lp, LEAF_NU, LEAF_NV)
        vparam = np.stack([s, lat, s / lp.length_m], axis=-1)
        self.add(
            verts,
            grid_triangles(LEAF_NU, LEAF_NV),
            cls=PointClass.LEAF,
            leaf_id=leaf_id,
            plant_id=plant_id,
            color=color,
            tip_color=tip_color,
            vparam=vparam,
        )
        return leaf_truth(verts)

    def build(self) -> SurfaceSet:
        """The collected meshes as one :class:`SurfaceSet`."""
        if not self._parts:
            return SurfaceSet(holes=list(self.holes))
        cols = [np.concatenate(c) for c in zip(*self._parts)]
        return cast(Any, SurfaceSet)(*cols, holes=list(self.holes))


def leaf_grid(lp: LeafParams) -> np.ndarray:
    """The truth-resolution vertex grid of a blade, ``(LEAF_NU + 1, LEAF_NV + 1, 3)`` metres."""
    return leaf_surface(lp, LEAF_NU, LEAF_NV)[0]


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
            half = (
                0.5
                * lp.max_width_m
                * float(width_profile(np.array([u0]), u_max=lp.u_max, base_frac=lp.base_width_frac)[0])
            )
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
