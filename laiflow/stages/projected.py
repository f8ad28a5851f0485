"""``projected.*`` stages: A_PGL, the leaves projected on the soil (Eq. 7), on an occupancy grid."""

from __future__ import annotations

import numpy as np

from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams, param


class OccupancyGrid(Stage):
    """Lattice triangles projected with T = I - nn^T, rasterised; A_PGL = occupied cells x cell area."""

    name = "projected.occupancy_grid"
    version = "1.0"
    summary = "projected leaf area A_PGL: the leaf lattices projected on the soil (Eq. 7), counted on an occupancy grid"
    requires = ("cloud", "scale", "leaf_area")
    provides = ("projected_area",)

    class Params(StageParams):
        cell_size_m: float = param(0.003, "occupancy-grid cell size", unit="m", gt=0)

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.area.lattice import lattice_triangles
        from laiflow.geometry.area.projected import occupancy_area

        tris = [
            lattice_triangles(l.lattice_m, l.lattice_cells) for l in data.leaves.values() if l.lattice_m is not None
        ]
        if not tris:
            ctx.warn(
                "no leaf lattice to project (the primary area estimator gives none); A_PGL and the paper's ratio "
                "are unknown: make area.som the primary estimator (--set area.som.primary=true) for them",
                code="no_projection",
            )
            data.metrics["projected_leaf_area_m2"] = None
            return data
        try:
            res = occupancy_area(np.concatenate(tris), normal=data.up_vector(), cell_size=self.params.cell_size_m)
        except ValueError as exc:  # a grid too large: the input is not in metres and no scale was given
            raise StageError(
                self.id,
                f"{exc} (at {data.scale_m_per_unit:.6g} m/unit, {data.scale_source}); "
                "pass --plant-height or --scale if the input is not in metres",
            ) from None
        data.metrics["projected_leaf_area_m2"] = float(res.area_m2)
        data.projected = {"grid": res.grid, "origin": res.origin, "cell_size_m": res.cell_size}
        return data
