"""``cluster.*`` stages: Euclidean clusters of plant points (Section III-B)."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams, param, require_points


class Euclidean(Stage):
    """Euclidean cluster extraction: connected components of the radius graph."""

    name = "cluster.euclidean"
    version = "1.0"
    summary = "Euclidean clusters of the plant points (Section III-B); specks become noise, low soil clods ground"
    requires = ("cloud", "scale")
    provides = ("clusters",)

    class Params(StageParams):
        tolerance_spacing: float = param(
            4.0, "largest gap inside a cluster, in multiples of the measured point spacing", unit="spacing", gt=0
        )
        tolerance_m: float | None = param(
            None, "the same gap in metres, instead of the spacing multiple", unit="m", gt=0
        )
        min_points: int = param(30, "smaller clusters become noise", ge=1)
        min_extent_m: float = param(0.02, "clusters whose largest extent is smaller become noise", unit="m", ge=0)
        min_height_m: float = param(
            0.03,
            "height above the soil that a cluster must reach not to be a soil clod (which becomes ground)",
            unit="m",
            ge=0,
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.filters.clusters import euclidean_clusters

        p = self.params
        idx = np.flatnonzero(data.plant_mask())
        require_points(self.id, len(idx), p.min_points, "plant points", "check the ground and denoise stages")
        pts = data.metric(idx)
        tol = p.tolerance_m if p.tolerance_m is not None else p.tolerance_spacing * data.spacing_m
        lab = euclidean_clusters(pts, tolerance=tol, min_size=p.min_points)
        clusters = np.full(len(data.cloud), -1, dtype=np.int32)
        clusters[idx] = lab
        # Clusters with a tiny extent (soil bumps, specks) become noise.
        ok = lab >= 0
        if ok.any():
            order = np.argsort(lab[ok], kind="stable")
            sl, sp = lab[ok][order], pts[ok][order]
            starts = np.flatnonzero(np.r_[True, sl[1:] != sl[:-1]])
            ext = (np.maximum.reduceat(sp, starts) - np.minimum.reduceat(sp, starts)).max(axis=1)
            small = sl[starts][ext < p.min_extent_m]
            clusters[idx[np.isin(lab, small)]] = -1
            if data.ground is not None and data.ground.found and p.min_height_m > 0:
                top = np.maximum.reduceat(data.heights_m(idx[ok][order]), starts)
                # Rough soil: anything that stays within 3 soil half-thicknesses of the plane.
                band_m = float(data.metrics.get("soil_band_units", 0.0)) * data.scale_m_per_unit
                clods = sl[starts][top < max(p.min_height_m, 3.0 * band_m)]
                rows = idx[np.isin(lab, clods)]
                data.cloud.cls[rows] = PointClass.GROUND
                clusters[rows] = -2
        noise = idx[clusters[idx] == -1]
        data.cloud.cls[noise] = PointClass.NOISE
        clusters[clusters < 0] = -1
        # Renumber 0..C-1 by size.
        ids, inv, counts = np.unique(clusters[clusters >= 0], return_inverse=True, return_counts=True)
        order = np.argsort(-counts, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        clusters[clusters >= 0] = rank[inv]
        data.clusters = clusters
        require_points(
            self.id, len(ids), 1, "clusters", "no plant cluster is large enough; lower min_points or check the scale"
        )
        ctx.info("%d clusters", len(ids))
        return data
