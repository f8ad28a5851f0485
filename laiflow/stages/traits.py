"""``traits.*`` stages: per-leaf and per-plant traits."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import LaiflowError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.geometry.segment.leaves import MAX_LEAF_TO_HEIGHT as _MAX_LEAF_TO_HEIGHT
from laiflow.stages.base import Stage, StageParams, param, warn_unmeasured


class LeafTraits(Stage):
    """Midrib length, max width, inclination of the leaf base from vertical, point count, flags."""

    name = "traits.leaf"
    #: 1.1: dense leaves are thinned by a hash in their own frame (pose-free), another subset than 1.0's
    version = "1.1"
    summary = "per leaf: midrib length, max width, base inclination from vertical, point count, quality flags"
    requires = ("cloud", "scale", "leaves")
    provides = ("leaf_traits",)

    class Params(StageParams):
        partial_share: float = param(
            0.25,
            "flag a leaf 'partial' when holes or occlusion leave more than this share of its outline without points",
            gt=0,
            lt=1,
        )
        min_points: int = param(200, "flag a leaf 'sparse' below this many points", ge=1)

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.leaf.traits import leaf_traits

        leaf_rows = data.leaf_rows()
        up = data.up_vector()
        n_partial = 0
        failed: list[str] = []
        for leaf in ctx.progress(list(data.leaves.values()), what="leaves"):
            rows = leaf_rows(leaf.id)
            pts = data.metric(rows)
            leaf.n_points = len(rows)
            try:
                t = leaf_traits(pts, up=up, fit=leaf.fit(pts))
            except LaiflowError as exc:  # a degenerate leaf (a few points) must not sink the whole run
                failed.append(f"leaf {leaf.id} ({leaf.n_points} points): {exc}")
                if "unmeasured" not in leaf.flags:
                    leaf.flags.append("unmeasured")
                continue
            leaf.length_m, leaf.max_width_m = float(t.length_m), float(t.max_width_m)
            leaf.inclination_deg = float(t.inclination_deg)
            coverage = getattr(t, "coverage", None)
            if coverage is not None and coverage < 1 - self.params.partial_share and "partial" not in leaf.flags:
                leaf.flags.append("partial")
            if leaf.n_points < self.params.min_points and "sparse" not in leaf.flags:
                leaf.flags.append("sparse")
            n_partial += "partial" in leaf.flags
        warn_unmeasured(ctx, failed, "have no traits (too few points for a leaf frame)")
        if n_partial:
            ctx.warn(
                f"{n_partial} of {len(data.leaves)} leaves are partial (holes or occlusion); "
                "their areas are lower bounds (flag partial in leaves.csv; a scan from more sides fills them)",
                code="partial_leaves",
            )
        return data


#: A leaf longer than this times its plant's height is reported: 1.5. On the tune scenes
#: (exp1, exp3, exp6, seeds 0-4) the longest true leaf is at most 1.33 x its plant's height
#: (young plants' arching leaves); segmented "leaves" of 1.1-1.6 m on plants under 1 m
#: were stem and leaves merged (issue 28). The segmentation joins no fragments past it
#: (``laiflow.geometry.segment.leaves.MAX_LEAF_TO_HEIGHT``, the one copy).
MAX_LEAF_TO_HEIGHT = _MAX_LEAF_TO_HEIGHT


class PlantTraits(Stage):
    """Per plant: height above the soil, leaf count and leaf area."""

    name = "traits.plant"
    version = "1.2"
    summary = "per plant: height above the soil, leaf count, leaf area"
    requires = ("cloud", "scale", "plants", "leaf_area")
    provides = ("plant_traits",)

    class Params(StageParams):
        height_quantile: float = param(
            0.999, "quantile of the plant's point heights taken as its top (robust to floaters)", gt=0.5, le=1
        )
        from_foot: bool = param(
            True,
            "measure each plant from the soil around its own stem base (True) or from the fitted soil plane (False)",
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.scale.cloud_pass import grouped_heights
        from laiflow.geometry.scale.height import cloud_soil_levels_near

        c = data.cloud
        if data.ground is None:
            normal, offset = data.up_vector(), 0.0
        else:
            normal, offset = np.asarray(data.ground.normal, dtype=float), float(data.ground.offset)
        # one pass over the cloud: each plant's stem and leaf heights, with no copy of its rows
        ids, h, starts = grouped_heights(
            c.points,
            c.cls,
            c.plant_id,
            (PointClass.LEAF, PointClass.STEM),
            normal=normal,
            offset=offset,
            scale=data.scale_m_per_unit,
        )
        plants = list(data.plants.values())
        for plant in plants:
            k = int(np.searchsorted(ids, plant.id))
            lo, hi = (int(starts[k]), int(starts[k + 1])) if k < len(ids) and ids[k] == plant.id else (0, 0)
            plant.height_m = float(np.quantile(h[lo:hi], self.params.height_quantile)) if hi > lo else None
        measured = [p for p in plants if p.height_m is not None and p.base_m is not None]
        local = (
            self.params.from_foot
            and data.ground is not None
            and data.ground.found
            and np.count_nonzero(c.cls == PointClass.GROUND) >= 10
        )
        if local and measured:
            levels = cloud_soil_levels_near(
                np.array([p.base_m for p in measured]),
                c.points,
                c.cls,
                PointClass.GROUND,
                scale=data.scale_m_per_unit,
                normal=normal,
                offset=offset,
                radius=np.array([0.1 * float(p.height_m or 0.0) for p in measured]),
            )
            for p, level in zip(measured, levels):
                p.height_m = float(p.height_m or 0.0) - float(level)
        by_plant: dict[int, list] = {}
        for leaf in data.leaves.values():
            by_plant.setdefault(leaf.plant_id, []).append(leaf)
        for plant in plants:
            leaves = by_plant.get(plant.id, [])
            plant.n_leaves = len(leaves)
            areas = [l.area_m2 for l in leaves if l.area_m2 is not None]
            plant.leaf_area_m2 = float(sum(areas)) if areas else None
        self._check_stems_and_lengths(data, plants, by_plant, ctx)
        return data

    @staticmethod
    def _check_stems_and_lengths(data: FlowData, plants: list, by_plant: dict[int, list], ctx: RunContext) -> None:
        """Warn where a plant's stem got no points, or a leaf is far longer than its plant is tall."""
        c = data.cloud
        stem_rows = (c.cls == PointClass.STEM) & (c.plant_id >= 0)
        n_stem = np.bincount(c.plant_id[stem_rows], minlength=max(data.plants, default=-1) + 1)
        for plant in plants:
            leaves = by_plant.get(plant.id, [])
            where = "" if plant.base_m is None else " (base at " + ", ".join(f"{x:.3f}" for x in plant.base_m) + " m)"
            if leaves and (plant.id >= len(n_stem) or n_stem[plant.id] == 0):
                ctx.warn(
                    f"plant {plant.id}{where}: no point was labelled stem, so its stem is counted in its leaves' "
                    "area; check --up (the stem is searched along it) and the scale (stems up to 6 cm across), "
                    "or look at segmented.ply",
                    code="plant_without_stem",
                )
            if plant.height_m is None or plant.height_m <= 0:
                continue
            for leaf in leaves:
                if leaf.length_m is not None and leaf.length_m > MAX_LEAF_TO_HEIGHT * plant.height_m:
                    ctx.warn(
                        f"leaf {leaf.id} of plant {plant.id}{where} is {leaf.length_m:.3g} m long, more than "
                        f"{MAX_LEAF_TO_HEIGHT:g} x the plant's height ({plant.height_m:.3g} m): probably leaves or "
                        "leaf and stem merged; check --up and --plant-height/--scale, or look at segmented.ply",
                        code="leaf_longer_than_plant",
                    )
