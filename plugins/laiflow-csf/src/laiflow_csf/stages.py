"""``ground.csf``: cloth-simulation ground filter for uneven soil."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, GroundPlane
from laiflow.stages.base import Stage, StageParams, param, require_points

__all__ = ["Csf"]


class Csf(Stage):
    """Cloth simulation filter (Zhang et al. 2016): ground that need not be a plane."""

    name = "ground.csf"
    #: 1.1: takes RunOptions.soil_plane (laiflow.run's second pass over a potted plant) instead of the cloth
    #: 1.2: the cloth runs on one OpenMP thread (the package's loops race with more: the soil changed run to run)
    version = "1.2"
    summary = (
        "cloth-simulation ground filter for uneven soil; soil points become class ground, "
        "data.ground is the best plane through them"
    )
    requires = ("cloud",)
    provides = ("ground",)

    class Params(StageParams):
        cloth_resolution_spacing: float = param(
            10.0,
            "cloth particle spacing in multiples of the measured point spacing "
            "(finer follows smaller bumps, coarser bridges gaps under the canopy)",
            unit="spacing",
            gt=0,
        )
        cloth_resolution_m: float | None = param(
            None, "the same in metres; used instead when the input is known to be metric (--scale)", unit="m", gt=0
        )
        class_threshold_spacing: float = param(
            3.0,
            "distance from the settled cloth counted as soil, in multiples of the measured point spacing",
            unit="spacing",
            gt=0,
        )
        class_threshold_m: float | None = param(
            None,
            "the same distance in metres; used instead when the input is known to be metric (--scale)",
            unit="m",
            gt=0,
        )
        rigidness: int = param(
            1, "cloth rigidness: 1 bumpy or steep soil (this plugin's use), 2 gentle relief, 3 flat", ge=1, le=3
        )
        iterations: int = param(500, "cloth simulation steps", ge=10, le=10000)
        time_step: float = param(0.65, "cloth simulation step size", gt=0, le=2)
        slope_smooth: bool = param(False, "CSF's post-processing of steep slopes")

    def _length(self, spacing_mult: float, metres: float | None, spacing: float, ctx: RunContext) -> float:
        if metres is not None and ctx.options.scale_m_per_unit is not None:
            return metres / ctx.options.scale_m_per_unit
        return spacing_mult * spacing

    def _up(self, data: FlowData, threshold: float, ctx: RunContext) -> np.ndarray:
        if data.up is not None:
            return np.asarray(data.up, dtype=float)
        if data.ground is not None and data.ground.found:
            return np.asarray(data.ground.normal, dtype=float)
        from laiflow.geometry.ground import fit_ground_plane

        fit = fit_ground_plane(data.cloud.points, threshold=threshold, rng=ctx.rng())
        if fit.found:
            return np.asarray(fit.normal, dtype=float)
        ctx.warn("cannot tell which way is up (no --up, no soil plane); assuming +z", code="up_assumed")
        return np.array([0.0, 0.0, 1.0])

    def _frame_scale(self, pts: np.ndarray, up: np.ndarray, ctx: RunContext) -> float:
        """Metres per input unit if known (--scale, --plant-height), else the height span as 1 m."""
        o = ctx.options
        if o.scale_m_per_unit is not None:
            return float(o.scale_m_per_unit)
        span = float(np.ptp(pts @ up))
        if span <= 0:
            return 1.0
        return (o.plant_height_m if o.plant_height_m is not None else 1.0) / span

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry import point_spacing
        from laiflow_csf.cloth import cloth_ground

        p = self.params
        pts = data.cloud.points
        require_points(self.id, len(pts), 50, "points", "the cloud is too small to find the soil")
        data.spacing = point_spacing(pts, rng=ctx.rng())
        threshold = self._length(p.class_threshold_spacing, p.class_threshold_m, data.spacing, ctx)
        if ctx.options.soil_plane is not None:
            # laiflow.run's second pass over a potted plant: the soil is the given plane (the pot's
            # rim); the points near it are ground, those below it (the pot's wall and bottom) noise,
            # as ground.ransac_plane labels them (so that no soil level is taken inside the pot)
            data.ground = GroundPlane.given(ctx.options.soil_plane)
            h = data.ground.heights(pts)
            data.cloud.cls[np.abs(h) <= threshold] = PointClass.GROUND
            data.cloud.cls[h < -threshold] = PointClass.NOISE
            ctx.info("soil plane given by the run options: %d ground points", int((np.abs(h) <= threshold).sum()))
            return data
        resolution = self._length(p.cloth_resolution_spacing, p.cloth_resolution_m, data.spacing, ctx)
        up = self._up(data, threshold, ctx)
        res = cloth_ground(
            pts,
            up=up,
            frame_scale=self._frame_scale(pts, up, ctx),
            cloth_resolution=resolution,
            class_threshold=threshold,
            rigidness=p.rigidness,
            iterations=p.iterations,
            time_step=p.time_step,
            slope_smooth=p.slope_smooth,
        )
        n_ground = int(res.is_ground.sum())
        if n_ground < 3:
            data.ground = GroundPlane(
                up, -float(np.percentile(pts @ up, 1.0)), False, "the cloth touched no soil points"
            )
            ctx.warn("no ground found by the cloth; using the lowest points as the base", code="no_ground")
            return data
        reason = (
            f"uneven soil: plane through the {n_ground} cloth-simulation ground points, "
            f"their rms height over it is {res.rms:.4g} input units"
        )
        data.ground = GroundPlane(np.asarray(res.normal, float), float(res.offset), True, reason)
        data.cloud.cls[res.is_ground] = PointClass.GROUND
        if res.rms > threshold:
            ctx.warn(
                f"the soil is uneven (rms {res.rms:.3g} input units over its best plane, more "
                f"than the {threshold:.3g} soil threshold); heights above the plane are approximate",
                code="uneven_soil",
            )
        ctx.info("cloth simulation: %d ground points, plane rms %.4g", n_ground, res.rms)
        return data
