"""``area.poisson_mesh`` and ``area.ball_pivoting``: leaf area from a surface mesh."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import PositiveFloat

from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, Leaf
from laiflow.stages.area import AreaStage
from laiflow.stages.base import param

__all__ = ["BallPivoting", "PoissonMesh"]


def _used_vertices(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray | None:
    if len(triangles) == 0:
        return None
    return vertices[np.unique(triangles)]


class PoissonMesh(AreaStage):
    """Screened Poisson surface per leaf, trimmed to an open one-sided sheet; area = its triangles."""

    name = "area.poisson_mesh"
    version = "1.0"
    summary = "screened Poisson surface per leaf, trimmed to the sampled one-sided sheet; area = sum of its triangles"

    class Params(AreaStage.Params):
        depth: int | None = param(
            None, "Poisson octree depth (default: finest cell about one point spacing)", ge=4, le=12
        )
        density_quantile: float = param(
            0.02, "drop mesh vertices whose Poisson density is below this quantile", ge=0, lt=0.5
        )
        max_distance_spacing: float = param(
            4.0,
            "drop triangles farther than this from every leaf point, in multiples of the leaf's point spacing",
            unit="spacing",
            gt=0,
        )
        min_normal_cos: float = param(
            0.5,
            "keep triangles whose normal agrees with the oriented point normals by at least this cosine "
            "(one side of a thick leaf)",
            gt=-1,
            lt=1,
        )
        normal_neighbours: int = param(
            20, "neighbours of the normal estimation; must span more than the leaf's thickness", ge=5, le=200
        )
        footprint_neighbours: int = param(
            16,
            "neighbours of the outline test that cuts the rim Poisson extrapolates past the leaf's edge",
            ge=6,
            le=100,
        )

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        from laiflow_poisson.mesh import poisson_sheet

        p = self.params
        res = poisson_sheet(
            points,
            depth=p.depth,
            density_quantile=p.density_quantile,
            max_distance_spacing=p.max_distance_spacing,
            min_normal_cos=p.min_normal_cos,
            normal_neighbours=p.normal_neighbours,
            footprint_neighbours=p.footprint_neighbours,
            reference=data.up_vector(),
        )
        return res.area_m2, _used_vertices(res.vertices, res.triangles), res.diagnostics


class BallPivoting(AreaStage):
    """Ball-pivoting mesh through each leaf's points; area = its triangles (holes and thickness bias it)."""

    name = "area.ball_pivoting"
    version = "1.0"
    summary = (
        "ball-pivoting mesh through each leaf's points; area = sum of its triangles "
        "(under-estimates sparse, over-estimates thick leaves)"
    )

    class Params(AreaStage.Params):
        radii_spacing: tuple[PositiveFloat, ...] = param(
            (2.0, 4.0, 8.0),
            "ball radii in multiples of the leaf's point spacing, smallest first",
            unit="spacing",
            min_length=1,
            max_length=6,
        )
        normal_neighbours: int = param(20, "neighbours of the normal estimation", ge=5, le=200)

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        from laiflow_poisson.mesh import ball_pivoting_sheet

        p = self.params
        res = ball_pivoting_sheet(
            points,
            radii_spacing=tuple(sorted(p.radii_spacing)),
            normal_neighbours=p.normal_neighbours,
            reference=data.up_vector(),
        )
        return res.area_m2, _used_vertices(res.vertices, res.triangles), res.diagnostics
