"""``denoise.*`` stages: outliers become class noise (label, don't delete)."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams, param


class StatisticalOutlier(Stage):
    """Statistical outlier removal: mean k-neighbour distance beyond mean + ratio x std."""

    name = "denoise.statistical_outlier"
    version = "1.0"
    summary = "statistical outliers of the plant points (mean k-neighbour distance far above the cloud's) become noise"
    requires = ("cloud",)
    provides = ("noise",)

    class Params(StageParams):
        k: int = param(16, "neighbours per point", ge=2, le=256)
        std_ratio: float = param(2.5, "outlier when the mean neighbour distance exceeds mean + std_ratio x std", gt=0)

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.filters.outliers import statistical_outliers

        idx = np.flatnonzero(data.plant_mask())
        if len(idx) > self.params.k:
            bad = statistical_outliers(data.cloud.points[idx], k=self.params.k, std_ratio=self.params.std_ratio)
            data.cloud.cls[idx[bad]] = PointClass.NOISE
            ctx.info("%d outliers", int(bad.sum()))
        return data


class RadiusOutlier(Stage):
    """Radius outlier removal: fewer than ``min_neighbors`` within the radius."""

    name = "denoise.radius_outlier"
    version = "1.0"
    summary = "plant points with too few neighbours within a radius become class noise"
    requires = ("cloud",)
    provides = ("noise",)

    class Params(StageParams):
        radius_spacing: float = param(
            4.0, "search radius in multiples of the measured point spacing", unit="spacing", gt=0
        )
        min_neighbors: int = param(4, "fewest neighbours within the radius to keep a point", ge=1)

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry._core.spacing import point_spacing
        from laiflow.geometry.filters.outliers import radius_outliers

        if data.spacing is None:
            data.spacing = point_spacing(data.cloud.points, rng=ctx.rng())
        idx = np.flatnonzero(data.plant_mask())
        if len(idx):
            bad = radius_outliers(
                data.cloud.points[idx],
                radius=self.params.radius_spacing * data.spacing,
                min_neighbors=self.params.min_neighbors,
            )
            data.cloud.cls[idx[bad]] = PointClass.NOISE
        return data
