"""``ground.*`` stages: find the soil and label it class 0."""

from __future__ import annotations

from typing import Any

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, GroundPlane
from laiflow.stages.base import Stage, StageParams, param, require_points


class RansacPlane(Stage):
    """RANSAC soil plane (Section III-A), robust to plants outnumbering the soil and to tilt."""

    name = "ground.ransac_plane"
    version = "1.0"
    summary = "soil plane by RANSAC (Section III-A): its points become class ground, its normal points to the plants"
    requires = ("cloud",)
    provides = ("ground",)

    class Params(StageParams):
        threshold_spacing: float = param(
            3.0,
            "distance from the plane counted as soil, in multiples of the measured point spacing",
            unit="spacing",
            gt=0,
        )
        threshold_m: float | None = param(
            None,
            "the same distance in metres, used instead when the input is known to be metric (--scale or metric input)",
            unit="m",
            gt=0,
        )
        iterations: int = param(1000, "RANSAC hypotheses", ge=10, le=100000)
        max_tilt_deg: float = param(
            45.0, "with --up: largest angle between the soil normal and up", unit="deg", gt=0, le=90
        )
        below_as_noise: bool = param(
            True,
            "label points more than the threshold below the soil as noise (on the second pass of a pot: ground)",
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry._core.spacing import point_spacing
        from laiflow.geometry.ground.acceptance import soil_band
        from laiflow.geometry.ground.plane import fit_ground_plane

        p = self.params
        pts = data.cloud.points
        require_points(self.id, len(pts), 50, "points", "the cloud is too small to find a soil plane")
        try:
            data.spacing = point_spacing(pts, rng=ctx.rng())
        except ValueError:
            n_distinct = len(np.unique(pts, axis=0))
            raise StageError(
                self.id,
                f"the {len(pts)} points sit at only {n_distinct} distinct location(s); "
                "the cloud holds no surface to measure (check the export)",
            ) from None
        if p.threshold_m is not None and ctx.options.scale_m_per_unit is not None:
            threshold = p.threshold_m / ctx.options.scale_m_per_unit
        else:
            threshold = p.threshold_spacing * data.spacing
        if ctx.options.soil_plane is not None:
            # second pass over a potted plant: the soil is at the stem foot, on the pot's rim
            data.ground = GroundPlane.given(ctx.options.soil_plane)
            base = "pot rim (the soil at the stem foot, found by a first pass)"
            up_how: dict[str, Any] = {"source": "pot rim"}
        else:
            fit = fit_ground_plane(
                pts,
                threshold=threshold,
                up_hint=None if data.up is None else np.asarray(data.up),
                max_tilt_deg=p.max_tilt_deg,
                iterations=p.iterations,
                rng=ctx.rng(),
                spacing=data.spacing,
            )
            data.ground = GroundPlane(np.asarray(fit.normal, float), float(fit.offset), bool(fit.found), fit.reason)
            base = fit.base
            if data.up is not None:
                up_how = {"source": "given"}
            elif fit.found:
                up_how = {"source": "soil normal"}
            else:
                up_how, base = self._estimated(data, pts, ctx, base)
        used = data.ground.normal if up_how["source"] != "given" else np.asarray(data.up, float)
        up_how["vector"] = [round(float(x), 6) for x in used / np.linalg.norm(used)]
        data.metrics["up"] = up_how
        ctx.info("up: %s %s", up_how["source"], up_how["vector"])
        ctx.info("base: %s", base)
        if data.ground.found:
            h = data.ground.heights(pts)
            band = soil_band(h, threshold=threshold)
            data.cloud.cls[(h >= -2 * band) & (h <= band)] = PointClass.GROUND
            if ctx.options.soil_plane is not None:
                # the pot pass: below the soil at the stem foot are the pot's wall and foot and what it
                # stands on, not plant and not noise
                data.cloud.cls[h < -2 * band] = PointClass.GROUND
            elif p.below_as_noise:
                data.cloud.cls[h < -2 * band] = PointClass.NOISE
            data.metrics["soil_band_units"] = band
            ctx.info(
                "soil plane with %d points (band %.3g units)", int((data.cloud.cls == PointClass.GROUND).sum()), band
            )
        elif data.up is None and up_how["source"] == "assumed +z":
            # up is assumed: a cloud whose up axis is another would get a wrong base and wrong heights
            guess = (
                f"; the cloud's shape suggests up {up_how['estimate']} but unsure ({up_how['reason']})"
                if "estimate" in up_how
                else ""
            )
            ctx.warn(
                f"no ground found ({data.ground.reason}); using +z as up{guess}: pass --up if the cloud's up axis "
                f"is another (the base at the {base})",
                code="no_ground",
            )
        elif data.up is None:
            ctx.info(
                "no soil plane (%s): up estimated (%s), the base at the %s", data.ground.reason, up_how["reason"], base
            )
        else:
            # a plant-only cloud with --up: nothing is wrong, the base is the stem foot
            ctx.info("no soil plane (%s): the base is normal to --up", data.ground.reason)
        return data

    @staticmethod
    def _estimated(data: FlowData, pts: np.ndarray, ctx: RunContext, base: str) -> tuple[dict[str, Any], str]:
        """Up from the cloud's shape (:func:`~laiflow.geometry.ground.up.estimate_up`) and the base normal to it.

        Returns how up was obtained (``result.json``'s ``up``) and how the base was laid.
        """
        from laiflow.geometry.ground.foot import fallback_base
        from laiflow.geometry.ground.up import estimate_up

        assert data.ground is not None and data.spacing is not None
        keep = data.cloud.cls != PointClass.NOISE
        try:
            est = estimate_up(pts[keep], spacing=float(data.spacing), rng=ctx.rng())
        except ValueError as exc:
            return {"source": "assumed +z", "reason": str(exc)}, base
        found = {"method": est.method, "confidence": est.confidence, "reason": est.reason}
        if est.confidence != "sure":
            # An unsure estimate is not used: +z stays and the warning names the estimate and --up. On
            # the tune scenes at the generator's own tilts (up to 30 deg, soil cut away, 40 clouds) this
            # gives a 10.8 deg median error, at most 29.2, where using every estimate leaves 11 of 40
            # over 30 deg (at tilts up to 180 deg the fallback is worse: 40.6 deg median). Reported, not
            # chosen on: on Label3DMaize, using every estimate turned 4 of 12 upright plants upside down.
            return {"source": "assumed +z", "estimate": [round(float(x), 6) for x in est.up], **found}, base
        b = fallback_base(pts[keep], up=est.up, spacing=float(data.spacing))
        data.ground = GroundPlane(np.asarray(est.up, float), float(b.offset), False, data.ground.reason)
        return {"source": "estimated", **found}, b.how
