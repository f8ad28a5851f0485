"""``uncertainty.*`` stages: an interval for every leaf's area, its plant's and the scene's (beyond the paper)."""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from laiflow.errors import LaiflowError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, Leaf
from laiflow.geometry._core.thinning import available_cores
from laiflow.geometry.area.interval import CONTACT_SCALE
from laiflow.stages.base import Stage, StageParams, param

log = logging.getLogger(__name__)


def leaf_contact_shares(data: FlowData) -> dict[int, float]:
    """Every leaf's contact share (:func:`~laiflow.geometry.area.interval.contact_shares`) among the
    leaf and stem points of the flow, neighbours searched within 3 point spacings: the seam term of
    :class:`SplitHalf`, and what ``benchmarks/interval_calibration.py`` calibrates it on."""
    from laiflow.cloud import PointClass
    from laiflow.geometry.area.interval import contact_shares

    c = data.cloud
    on = np.flatnonzero((c.cls == PointClass.LEAF) | (c.cls == PointClass.STEM))
    lab = np.where(c.cls[on] == PointClass.LEAF, c.leaf_id[on], -1)
    return contact_shares(data.metric(on), lab, touch=3.0 * data.spacing_m)


class SplitHalf(Stage):
    """Interval of each leaf's area from the primary estimator run again on two random halves of its points.

    See :mod:`laiflow.geometry.area.interval` for the model and its constants. Leaves get
    ``area_lo_m2`` / ``area_hi_m2``; plants and the scene the sums of their leaves' bounds
    (errors of one estimator on one plant are taken to move together: the conservative sum);
    the LAI ratio's bounds are the leaf-area bounds over the same projected area. It costs about
    one more run of the primary estimator (two halves of the points). Put it after the area
    stages (and after the traits, which then keep the whole leaf's frame).
    """

    name = "uncertainty.split_half"
    version = "1.0"
    summary = (
        "interval of each leaf's, plant's and the scene's leaf area: the primary estimator on two random halves "
        "of each leaf's points (spread and density sensitivity), calibrated on the tune family"
    )
    requires = ("cloud", "scale", "leaves", "leaf_area")
    provides = ("leaf_area_interval",)

    class Params(StageParams):
        level: float = param(
            0.8, "nominal coverage of the intervals (calibrated at 0.8 on the tune family)", gt=0, lt=1
        )
        contact_scale: float = param(
            CONTACT_SCALE,
            "relative standard error per unit of a leaf's seam share with other organs (0: labels taken as exact)",
            ge=0,
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.area.interval import leaf_area_interval, relative_sigma, split_halves

        est = data.estimator_stages.get(data.primary_area or "")
        if est is None:
            raise LaiflowError(
                "uncertainty.split_half needs an area stage before it in the flow (e.g. area.som): "
                "move it after the area stages"
            )
        leaf_rows = data.leaf_rows()
        level = float(self.params.level)
        missing = 0
        leaves = [lf for lf in data.leaves.values() if lf.area_m2]
        scale_c = float(self.params.contact_scale)
        contact = leaf_contact_shares(data) if scale_c > 0 and leaves else {}

        def bounds(leaf: Leaf) -> tuple[float, float]:
            pts = data.metric(leaf_rows(leaf.id))
            a_idx, b_idx = split_halves(len(pts), rng=ctx.rng(leaf.id + 7919))
            keep = leaf.fit_cache  # the halves must not replace the whole leaf's frame
            halves = []
            for idx in (a_idx, b_idx):
                try:
                    halves.append(float(est.estimate(pts[idx], leaf, data, ctx)[0]))
                except LaiflowError:
                    halves.append(float("nan"))
            leaf.fit_cache = keep
            area = float(leaf.area_m2 or 0.0)
            sigma = relative_sigma(area, *halves)
            flagged = bool({"partial", "occluded"} & set(leaf.flags))
            seam = scale_c * contact.get(leaf.id, 0.0)
            return leaf_area_interval(area, sigma, level=level, flagged=flagged, contact=seam)

        threads = min(2, available_cores()) if getattr(est, "thread_safe", False) and len(leaves) >= 8 else 1
        with ThreadPoolExecutor(threads, thread_name_prefix="laiflow-interval") as ex:
            for leaf, (lo, hi) in zip(leaves, ctx.progress(ex.map(bounds, leaves), total=len(leaves), what="leaves")):
                if np.isfinite(lo):
                    leaf.area_lo_m2, leaf.area_hi_m2 = lo, hi
                else:  # a half too small to measure: no interval rather than a made-up one
                    missing += 1

        # a leaf too small to split counts at its area in the plant's and the scene's bounds
        def lo_of(lf: Leaf) -> float:
            return float(lf.area_lo_m2 if lf.area_lo_m2 is not None else lf.area_m2 or 0.0)

        def hi_of(lf: Leaf) -> float:
            return float(lf.area_hi_m2 if lf.area_hi_m2 is not None else lf.area_m2 or 0.0)

        for plant in data.plants.values():
            own = [lf for lf in data.leaves.values() if lf.plant_id == plant.id and lf.area_m2]
            if own:
                plant.leaf_area_lo_m2 = sum(lo_of(lf) for lf in own)
                plant.leaf_area_hi_m2 = sum(hi_of(lf) for lf in own)
        m = data.metrics
        if leaves:
            lo_total, hi_total = sum(lo_of(lf) for lf in leaves), sum(hi_of(lf) for lf in leaves)
            m["leaf_area_interval_m2"] = [lo_total, hi_total]
            a_pgl = m.get("projected_leaf_area_m2")
            if a_pgl:
                m["lai_interval"] = [lo_total / a_pgl, hi_total / a_pgl]
            ground = m.get("ground_area_m2")
            if ground:
                m["lai_ground_interval"] = [lo_total / ground, hi_total / ground]
        m["interval_level"] = level
        if missing:
            log.info(
                "%d leaf area(s) got no interval: half of their points is too few to measure; they count at their "
                "area in the plants' and the scene's bounds",
                missing,
            )
        return data
