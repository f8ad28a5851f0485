"""``lai.*`` stages: LAI = A_GL / A_PGL (Eq. 1), and the agronomic LAI per ground area."""

from __future__ import annotations

from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams


class Ratio(Stage):
    """The paper's LAI (Eq. 1) and, with planting geometry, leaf area per unit ground area.

    References
    ----------
    .. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
       index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
       Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162 (Section III-A, Eq. 1).
    """

    name = "lai.ratio"
    version = "1.0"
    summary = (
        "LAI = A_GL / A_PGL (Eq. 1), and leaf area per ground area given --row-spacing/--plant-spacing or --ground-area"
    )
    requires = ("cloud", "leaf_area", "projected_area")
    provides = ("lai",)

    class Params(StageParams):
        pass

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        m = data.metrics
        a_gl, a_pgl = m.get("leaf_area_m2"), m.get("projected_leaf_area_m2")
        m["lai"] = a_gl / a_pgl if a_gl is not None and a_pgl else None
        o = ctx.options
        ground = o.ground_area_m2
        if ground is None and o.row_spacing_m and o.plant_spacing_m:
            n = max(len(data.plants), 1)
            ground = o.row_spacing_m * o.plant_spacing_m * n
        m["ground_area_m2"] = ground
        m["lai_ground"] = a_gl / ground if a_gl is not None and ground else None
        return data
