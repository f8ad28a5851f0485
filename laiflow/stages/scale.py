"""``scale.*`` stages: metres per input unit (Eq. 8), after which everything is metric."""

from __future__ import annotations

import numpy as np

from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams, param, require_points


class PlantHeight(Stage):
    """Eq. 8: s = h_real / h_reconstructed, from the real height of the tallest plant."""

    name = "scale.plant_height"
    version = "1.0"
    summary = "metres per input unit: the tallest plant's real over reconstructed height (Eq. 8), or --scale, or 1"
    requires = ("cloud", "ground")
    provides = ("scale",)

    class Params(StageParams):
        height_quantile: float = param(
            1.0,
            "quantile of the supported plant points' heights taken as the tallest plant's top",
            gt=0.5,
            le=1.0,
        )
        from_foot: bool = param(
            True,
            "measure the tallest plant from the soil at its own stem foot (True) or from the fitted soil plane (False)",
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.ground.foot import fallback_base
        from laiflow.geometry.scale.height import reconstructed_plant_height, scale_from_height
        from laiflow.geometry.scale.plausible import implausible_height, implausible_scale

        opts = ctx.options
        idx = np.flatnonzero(data.plant_mask())
        require_points(
            self.id,
            len(idx),
            10,
            "plant points above the soil",
            "check the ground stage's threshold or that the cloud holds plants",
        )
        pts = data.cloud.points[idx]
        g = data.ground
        if g is not None:
            # the soil, or the ground stage's base at the stem foot (strays below it do not move it)
            normal, offset = g.normal, g.offset
        else:
            normal = data.up_vector()
            offset = fallback_base(pts, up=normal, spacing=data.spacing_m / data.scale_m_per_unit).offset
        try:
            h_rec = float(
                reconstructed_plant_height(pts, normal=normal, offset=offset, quantile=self.params.height_quantile)
            )
        except ValueError as exc:  # isolated points only: nothing is supported
            raise StageError(
                self.id, f"no plant height can be measured ({exc}); check the ground stage or the cloud"
            ) from None
        if self.params.from_foot and g is not None and g.found and np.isfinite(h_rec) and h_rec > 0:
            h_rec -= self._soil_at_foot(data, pts, normal, offset, h_rec)
        if not (np.isfinite(h_rec) and h_rec > 0):
            raise StageError(
                self.id,
                f"the {len(idx)} plant points rise {h_rec:.3g} units above the soil, so the plants "
                "have no height (all points on one plane or line?); check the cloud or pass --up",
            )
        if opts.scale_m_per_unit is not None:
            s, source = float(opts.scale_m_per_unit), "--scale"
        elif opts.plant_height_m is not None:
            s = float(scale_from_height(opts.plant_height_m, h_rec))
            source = (
                f"--plant-height {opts.plant_height_m:g} m over a reconstructed height of {h_rec:.6g} units (Eq. 8)"
            )
            if (msg := implausible_height(opts.plant_height_m, s)) is not None:
                ctx.warn(msg, code="scale_implausible")
        else:
            s, source = 1.0, "assumed metres (no --plant-height or --scale given)"
        data.scale_m_per_unit = s
        data.scale_source = source
        given = opts.scale_m_per_unit is not None or opts.plant_height_m is not None
        if (msg := implausible_scale(h_rec * s, data.spacing_m, s, scale_given=given)) is not None:
            ctx.warn(msg, code="scale_implausible")
        data.metrics["reconstructed_height_units"] = h_rec
        return data

    @staticmethod
    def _soil_at_foot(data: FlowData, pts: np.ndarray, normal: np.ndarray, offset: float, h_top: float) -> float:
        """Soil height above the plane at the tallest plant's stem foot (0 when it cannot be read)."""
        from laiflow.cloud import PointClass
        from laiflow.geometry.scale.height import heights_above_plane, soil_height_at_foot

        h = heights_above_plane(pts, normal=normal, offset=offset)
        top = int(np.argmin(np.abs(h - h_top)))
        soil = data.cloud.points[data.cloud.cls == PointClass.GROUND]
        band = data.metrics.get("soil_band_units")
        if band is not None:  # the soil near the plane, not a pot's wall and foot below it
            soil = soil[heights_above_plane(soil, normal=normal, offset=offset) >= -2.0 * float(band)]
        level, foot = soil_height_at_foot(
            pts,
            h,
            top=top,
            soil_points=soil,
            soil_heights=heights_above_plane(soil, normal=normal, offset=offset),
            normal=normal,
            spacing=data.spacing_m / data.scale_m_per_unit,
        )
        data.metrics["soil_at_foot_units"] = level
        if foot is not None:
            data.metrics["tallest_plant_foot"] = [float(c) for c in foot + data.cloud.offset]
        return level
