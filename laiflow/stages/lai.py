"""``lai.*`` stages: the paper's ratio A_GL / A_PGL (Eq. 1), and the LAI per ground area of the plot."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams


class Ratio(Stage):
    """The paper's LAI (Eq. 1) and the leaf area per unit ground area of the plot.

    The ground area comes from the plot itself, never from the number of stems found:
    ``--ground-area``; else the rows found from the stems, their length times the row
    spacing (``--row-spacing`` / ``--plant-spacing`` when given, else measured from the
    stems); else the extent of the soil seen (:mod:`laiflow.geometry.plot`). With the
    planting geometry given, the plant count it implies for that area is compared with the
    stems found, and a mismatch is warned about.

    References
    ----------
    .. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
       index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
       Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162 (Section III-A, Eq. 1).
    """

    name = "lai.ratio"
    version = "2.0"
    summary = (
        "the paper's ratio A_GL / A_PGL (Eq. 1), and leaf area per ground area of the plot (its rows' length x "
        "row spacing, --ground-area, or the soil's extent)"
    )
    requires = ("cloud", "leaf_area", "projected_area")
    provides = ("lai",)

    class Params(StageParams):
        pass

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.area.projected import plane_basis
        from laiflow.geometry.plot import find_rows, plot_ground_area

        m = data.metrics
        a_gl, a_pgl = m.get("leaf_area_m2"), m.get("projected_leaf_area_m2")
        m["paper_lai_ratio"] = a_gl / a_pgl if a_gl is not None and a_pgl else None
        m["lai"] = m["paper_lai_ratio"]  # the old name of the paper's ratio, kept for one release
        o = ctx.options
        axes = plane_basis(data.up_vector())  # the soil plane's (u, v), as the projected area's
        with_base = [p for p in sorted(data.plants.values(), key=lambda p: p.id) if p.base_m is not None]
        bases = np.asarray([p.base_m for p in with_base], float).reshape(-1, 3)
        stems_xy = bases @ axes.T
        rows = find_rows(stems_xy, row_spacing_m=o.row_spacing_m, plant_spacing_m=o.plant_spacing_m)

        def soil_xy() -> np.ndarray | None:  # only when neither the option nor the rows give the area
            soil = np.flatnonzero(data.cloud.cls == PointClass.GROUND)
            return data.metric(soil) @ axes.T if len(soil) >= 3 else None

        ground = plot_ground_area(
            rows,
            soil_xy,
            ground_area_m2=o.ground_area_m2,
            row_spacing_m=o.row_spacing_m,
            plant_spacing_m=o.plant_spacing_m,
        )
        m["rows"] = rows.to_dict(axes, [p.id for p in with_base])
        m["ground_area_m2"] = None if ground is None else ground.area_m2
        m["ground_area_source"] = None if ground is None else ground.source
        m["lai_ground"] = a_gl / ground.area_m2 if a_gl is not None and ground is not None else None
        if ground is None or ground.source == "soil_hull":
            ctx.info(
                "%s; for the LAI on the plants' own ground give --row-spacing and --plant-spacing, or --ground-area",
                "no ground area: no rows to measure the spacings from and no soil"
                if ground is None
                else f"LAI per ground area over the soil the scan saw ({ground.area_m2:.4g} m2, its convex hull): "
                "there are no two rows to measure the spacings from",
            )
        if ground is not None and ground.implied_plants is not None:
            m["implied_plants"] = ground.implied_plants
            found = len(data.plants)
            if abs(ground.implied_plants - found) >= 1:  # a whole plant more or less than the geometry implies
                ctx.warn(
                    f"--row-spacing {o.row_spacing_m:g} m and --plant-spacing {o.plant_spacing_m:g} m imply "
                    f"{ground.implied_plants:.3g} plants on the plot's {ground.area_m2:.4g} m2 ({ground.source}), "
                    f"but {found} stems were found: gaps in the rows, or stems missed or split (see plants.csv and "
                    "rows in result.json); the LAI per ground area uses the plot's area, not the stems found x the "
                    "spacings: check the spacings, or give --ground-area",
                    code="plant_count_mismatch",
                )
        return data
