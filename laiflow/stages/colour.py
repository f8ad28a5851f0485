"""``ground.excess_green``: soil versus plant by colour (excess green), alone or refining a plane."""

from __future__ import annotations

from typing import Literal

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, GroundPlane
from laiflow.stages.base import Stage, StageParams, param, require_points

#: Per-point field set by mode ``refine``: soil-coloured points kept as plant (far above the soil).
BROWN_FIELD = "soil_coloured_plant"


class ExcessGreen(Stage):
    """Excess green ``2g - r - b`` on chromatic coordinates, Otsu-thresholded: green is plant, the rest soil."""

    name = "ground.excess_green"
    #: 1.1: mode replace takes RunOptions.soil_plane (laiflow.run's second pass over a potted plant)
    version = "1.1"
    summary = (
        "soil and plants by colour: the excess-green index, Otsu-thresholded, labels the soil alone (replace) "
        "or corrects a soil plane's labels (refine)"
    )
    requires = ("cloud",)
    provides = ("ground",)

    class Params(StageParams):
        mode: Literal["replace", "refine"] = param(
            "replace",
            "replace: colour alone labels the soil and fits its plane; refine: it corrects ground.ransac_plane's soil",
        )
        threshold: float | None = param(
            None,
            "excess-green value above which a point is plant (default: Otsu's threshold of the cloud)",
            ge=-1,
            le=2,
        )
        min_separation: float = param(
            0.05,
            "smallest difference of the plant and soil classes' mean excess green for the colours to be trusted",
            gt=0,
            le=3,
        )
        near_spacing: float = param(
            3.0,
            "refine: distance from the plane counted as near, in multiples of the measured point spacing",
            unit="spacing",
            gt=0,
        )
        far_spacing: float = param(
            10.0,
            "refine: height above the plane, in point spacings, above which soil-coloured points stay plant",
            unit="spacing",
            gt=0,
        )

    params: Params

    def _split(self, data: FlowData, ctx: RunContext) -> np.ndarray | None:
        """Boolean 'green' per point, or None when the colours do not separate two classes."""
        from laiflow.geometry.filters.colour import excess_green, otsu_threshold

        if data.cloud.colors is None:
            raise StageError(self.id, "the cloud has no RGB colours; use ground.ransac_plane (geometry only) instead")
        exg = excess_green(data.cloud.colors)
        if self.params.threshold is not None:
            return exg > self.params.threshold
        t, separation = otsu_threshold(exg)
        ctx.info("excess-green Otsu threshold %.3f (class means %.3f apart)", t, separation)
        if separation < self.params.min_separation:
            return None
        return exg > t

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry._core.spacing import point_spacing

        p = self.params
        pts = data.cloud.points
        require_points(self.id, len(pts), 50, "points", "the cloud is too small to find the soil")
        if p.mode == "refine" and (data.ground is None or not data.ground.found):
            raise StageError(
                self.id,
                "mode refine needs a soil plane from an earlier stage; "
                "put ground.ransac_plane before it or use mode: replace",
            )
        green = self._split(data, ctx)
        if green is None:
            msg = (
                f"the colours do not separate plants from soil (excess-green classes less than "
                f"{p.min_separation} apart)"
            )
            if p.mode == "replace":
                raise StageError(self.id, msg + "; use ground.ransac_plane, or give threshold explicitly")
            ctx.warn(
                msg + f"; soil labels left as the plane set them (--set {self.id}.threshold=VALUE splits them)",
                code="colour_ambiguous",
            )
            return data
        if data.spacing is None:
            data.spacing = point_spacing(pts, rng=ctx.rng())
        if p.mode == "replace":
            return self._replace(data, green, ctx)
        return self._refine(data, green, ctx)

    def _replace(self, data: FlowData, green: np.ndarray, ctx: RunContext) -> FlowData:
        assert data.spacing is not None  # set by run() before it calls this
        cls = data.cloud.cls
        soil = ~green & (cls != PointClass.NOISE)
        if ctx.options.soil_plane is not None:
            # laiflow.run's second pass over a potted plant: the soil is at the pot's rim, and what
            # lies below it (the pot's wall and bottom, what it stands on) is ground whatever its
            # colour, as ground.ransac_plane labels it (the scale stage reads the soil level at the
            # foot from the ground points near the plane only, so none is taken inside the pot)
            data.ground = GroundPlane.given(ctx.options.soil_plane)
            below = data.ground.heights(data.cloud.points) < -3.0 * float(data.spacing)
            cls[below] = PointClass.GROUND
            data.metrics["soil_band_units"] = 1.5 * float(data.spacing)  # the soil is what lies above `below`
            soil &= ~below
            green = green & ~below
        else:
            data.ground = self._colour_plane(data, soil, green, ctx)
        cls[soil] = PointClass.GROUND
        cls[green & (cls == PointClass.GROUND)] = PointClass.UNASSIGNED
        ctx.info("colour: %d soil points, %d plant points", int(soil.sum()), int(green.sum()))
        return data

    def _colour_plane(self, data: FlowData, soil: np.ndarray, green: np.ndarray, ctx: RunContext) -> GroundPlane:
        """The soil plane through the soil-coloured points, its normal towards the green ones."""
        from laiflow.geometry.ground.plane import fit_ground_plane

        assert data.spacing is not None  # set by run()
        require_points(
            self.id, int(soil.sum()), 3, "soil-coloured points", "the colours show no soil; use ground.ransac_plane"
        )
        pts = data.cloud.points
        up = None if data.up is None else np.asarray(data.up, dtype=float)
        fit = fit_ground_plane(
            pts[soil], threshold=3.0 * float(data.spacing), up_hint=up, rng=ctx.rng(), spacing=float(data.spacing)
        )
        if fit.found:
            normal, offset, reason = (
                np.asarray(fit.normal, float),
                float(fit.offset),
                "plane through the soil-coloured points",
            )
        else:
            c = pts[soil] - pts[soil].mean(axis=0)
            normal = np.linalg.eigh(c.T @ c)[1][:, 0]
            offset = -float(normal @ pts[soil].mean(axis=0))
            reason = f"least-squares plane through the soil-coloured points (RANSAC: {fit.reason})"
        if up is not None:
            flip = normal @ up < 0
        elif green.any():
            flip = pts[green].mean(axis=0) @ normal + offset < 0  # the plants are above the soil
        else:
            flip = normal[2] < 0
        if flip:
            normal, offset = -normal, -offset
        return GroundPlane(normal, offset, True, reason)

    def _refine(self, data: FlowData, green: np.ndarray, ctx: RunContext) -> FlowData:
        p = self.params
        assert data.spacing is not None and data.ground is not None  # run() checked the plane and set the spacing
        cls = data.cloud.cls
        h = data.ground.heights(data.cloud.points)
        near = np.abs(h) <= p.near_spacing * float(data.spacing)
        was_ground = cls == PointClass.GROUND
        freed = was_ground & green
        cls[freed] = PointClass.UNASSIGNED
        added = near & ~green & (cls == PointClass.UNASSIGNED)
        cls[added] = PointClass.GROUND
        brown_far = ~green & (h > p.far_spacing * float(data.spacing)) & (cls != PointClass.NOISE)
        data.cloud.fields[BROWN_FIELD] = brown_far.astype(np.uint8)
        if brown_far.any():
            ctx.warn(
                f"{int(brown_far.sum())} soil-coloured points lie far above the soil (dead leaves or "
                f"bare stems?); they stay plant, flagged in the field '{BROWN_FIELD}'",
                code="brown_plant",
            )
        ctx.info(
            "colour refine: %d green points freed from the soil, %d soil-coloured points added",
            int(freed.sum()),
            int(added.sum()),
        )
        return data
