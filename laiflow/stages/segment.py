"""``skeleton.*`` and ``segment.*`` stages: split plant clusters into leaves and stem.

The skeleton stage builds a geodesic level-set skeleton per Euclidean cluster; the SKF
stage follows smooth midribs from the skeleton's endpoints (Eqs. 2-6) and assigns the
cluster's points to leaves (class leaf, ``leaf_id``) and stem (class stem).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, Leaf
from laiflow.geometry._core.thinning import GRAPH_POINTS
from laiflow.geometry.segment.leaves import LeafRules
from laiflow.geometry.segment.skf import SkfParams
from laiflow.geometry.segment.trunk import TrunkRules
from laiflow.stages.base import Stage, StageParams, param


def metric_plane(data: FlowData) -> tuple[np.ndarray, float]:
    """(up, offset) of the soil in metric coordinates: height = x_m @ up + offset."""
    from laiflow.geometry.ground.plane import base_offset

    up = data.up_vector()
    if data.ground is not None and data.ground.found:
        return up, float(data.ground.offset) * data.scale_m_per_unit
    return up, base_offset(data.metric(data.cloud.cls != PointClass.NOISE) @ up)


def cluster_rows(data: FlowData) -> list[np.ndarray]:
    """Row indices of every cluster, largest first."""
    cl = data.clusters
    if cl is None:
        return []
    order = np.argsort(cl, kind="stable")
    sc = cl[order]
    start = np.searchsorted(sc, 0)  # rows of no cluster (-1) come first
    bounds = np.flatnonzero(np.diff(sc[start:])) + 1  # where the id changes, in order[start:]
    return [g for g in np.split(order[start:], bounds) if len(g)]


def find_scene_stems(data: FlowData) -> list:
    """Stems of every plant standing on the soil, found once per run and shared."""
    from laiflow.geometry.plants.stems import find_stems

    if data.stems is None:
        up, offset = metric_plane(data)
        rows = data.clusters >= 0 if data.clusters is not None else data.cloud.cls != PointClass.NOISE
        data.stems = find_stems(data.metric(rows), up=up, offset=offset, spacing=data.spacing_m)
    return data.stems


class LevelSetSkeleton(Stage):
    """Geodesic level-set skeleton per cluster: endpoint, intersection and standard nodes."""

    name = "skeleton.level_set"
    version = "1.3"
    summary = "3D skeleton per cluster from geodesic level sets rooted at the stem base; tips reach the leaf tips"
    requires = ("cloud", "scale", "clusters")
    provides = ("skeleton",)

    class Params(StageParams):
        bin_width_spacing: float | None = param(
            None,
            "geodesic level-set width in multiples of the measured point spacing (default: 6 x the surface sampling, which is the spacing or, on clumped multi-view clouds, more)",
            unit="spacing",
            gt=0,
        )
        graph_radius_spacing: float | None = param(
            None,
            "longest neighbourhood-graph edge in multiples of the surface sampling (the measured spacing or, on clumped multi-view clouds, more; default 4)",
            unit="spacing",
            gt=0,
        )
        max_points: int | None = param(
            GRAPH_POINTS,
            "point budget per cluster: a larger cluster is skeletonised on one point per voxel (the smallest voxel within the budget), every point taking its nearest kept point's node; null uses every point",
            ge=1000,
        )
        normal_weight: float = param(
            3.0,
            "where a cluster holds several plants, points go to the stem base nearest along a graph whose edges are stretched by 1 + w(1 - |n_i.n_j|) (surface normals), so a leaf lying across another plant's leaf stays with its own plant, and their level sets do not join across a bend of over 60 deg away from the stems; 0 is the plain geodesic and no bend rule; one plant: no effect",
            ge=0,
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.plants.stems import stems_in_cluster
        from laiflow.geometry.skeleton.level_sets import build_skeleton

        up, offset = metric_plane(data)
        spacing = data.spacing_m
        bw = None if self.params.bin_width_spacing is None else self.params.bin_width_spacing * spacing
        stems = find_scene_stems(data)
        data.skeletons = {}
        for c, rows in enumerate(ctx.progress(cluster_rows(data), what="clusters")):
            pts = data.metric(rows)
            mine = [stems[i] for i in stems_in_cluster(pts, stems, spacing=spacing)]
            roots = np.array([s.foot for s in mine]) if mine else None
            extra: dict[str, Any] = (
                {} if self.params.graph_radius_spacing is None else {"graph_radius": self.params.graph_radius_spacing}
            )
            sk = build_skeleton(
                pts,
                up=up,
                offset=offset,
                spacing=spacing,
                bin_width=bw,
                roots=roots,
                max_points=self.params.max_points,
                normal_weight=self.params.normal_weight,
                **extra,
            )
            data.skeletons[c] = (rows, sk)
        return data


class Skf(Stage):
    """Skeleton Kalman Filtering (Eqs. 2-6): midribs from skeleton tips become leaves."""

    name = "segment.skf"
    version = "1.5"
    summary = "Skeleton Kalman Filtering: smooth midribs followed from skeleton endpoints become leaves; the stem is labelled stem"
    requires = ("cloud", "scale", "skeleton")
    provides = ("leaves",)

    class Params(StageParams):
        d_threshold: float = param(
            SkfParams.d_threshold,
            "largest distance between the Kalman prediction and the next node (Eq. 6), in skeleton node spacings",
            unit="node spacing",
            gt=0,
        )
        sigma: float = param(
            SkfParams.sigma,
            "measurement noise sigma of R = sigma^2 I (Eq. 5), in node spacings",
            unit="node spacing",
            gt=0,
        )
        alpha: float = param(SkfParams.alpha, "constant acceleration of the motion model (Eq. 2)", ge=0)
        min_leaf_length: float = param(
            LeafRules.min_leaf_length, "shortest midrib counted as a leaf, in node spacings", unit="node spacing", gt=0
        )
        max_stem_tilt_deg: float = param(
            TrunkRules.max_stem_tilt, "largest angle from up of the stem's trunk", unit="deg", gt=0, le=90
        )
        min_leaf_points: int = param(
            30, "a midrib holding fewer points is not a leaf (its points stay unassigned)", ge=1
        )
        min_free_leaf_length: float = param(
            LeafRules.min_free_leaf_length,
            "shortest midrib counted as a leaf where its base end is not at the stem (shorter ones away from the stem are pieces of a leaf cut by a crossing leaf), in node spacings",
            unit="node spacing",
            gt=0,
        )
        max_skip: int = param(
            SkfParams.max_skip,
            "skeleton nodes a midrib may coast across where no node passes Eq. 6 (a crossing leaf); 0 is the paper's rule",
            ge=0,
        )
        merge_fragments: bool = param(
            LeafRules.merge, "join leaf pieces whose midribs continue each other in line, end to end"
        )
        rounds: int = param(
            LeafRules.rounds,
            "SKF rounds: 1 is the paper's single pass from the skeleton endpoints; 2 adds a pass from the loose ends of the nodes no leaf holds yet (a leaf's base between the stem and a crossing leaf)",
            ge=1,
        )
        leaf_base_reach: float = param(
            LeafRules.leaf_base_reach,
            "points of stem level sets outside the stem cylinder join the nearest leaf point within this many skeleton bin widths (leaf bases cut with the stem); farther ones stay stem",
            unit="bin width",
            gt=0,
        )
        max_stub_length: float = param(
            LeafRules.max_stub_length,
            "a leaf with a midrib shorter than this and fewer skeleton nodes, both ends away from the stem, bordering one other leaf only, is a piece of that leaf (holes tear such pieces off real leaves); 0 keeps them",
            unit="node spacing",
            ge=0,
        )
        stem_top_offset: float = param(
            TrunkRules.stem_top_offset,
            "the stem ends below its top run of trunk nodes lying farther than this many trunk half-widths from the axis of the trunk below them (the top leaf leaving the stem's top, 20-30 degrees from vertical); 0 keeps the whole climb",
            unit="half-width",
            ge=0,
        )

    params: Params

    def options(self) -> tuple[SkfParams, TrunkRules, LeafRules]:
        """The parameters as the options of :func:`~laiflow.geometry.segment.leaves.segment_leaves`."""
        p = self.params
        return (
            SkfParams(d_threshold=p.d_threshold, sigma=p.sigma, alpha=p.alpha, max_skip=p.max_skip),
            TrunkRules(max_stem_tilt=p.max_stem_tilt_deg, stem_top_offset=p.stem_top_offset),
            LeafRules(
                min_leaf_length=p.min_leaf_length,
                min_free_leaf_length=p.min_free_leaf_length,
                rounds=p.rounds,
                leaf_base_reach=p.leaf_base_reach,
                merge=p.merge_fragments,
                max_stub_length=p.max_stub_length,
            ),
        )

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.segment.leaves import segment_leaves

        p = self.params
        up, offset = metric_plane(data)
        spacing = data.spacing_m
        cloud = data.cloud
        skf_params, trunk_rules, leaf_rules = self.options()
        data.leaves = {}
        next_id = 0
        for c, (rows, sk) in ctx.progress(list(data.skeletons.items()), what="clusters"):
            seg = segment_leaves(
                data.metric(rows),
                sk,
                up=up,
                offset=offset,
                spacing=spacing,
                skf_params=skf_params,
                trunk_rules=trunk_rules,
                leaf_rules=leaf_rules,
            )
            cloud.cls[rows[seg.stem]] = PointClass.STEM
            for k, midrib in enumerate(seg.midribs):
                sel = rows[seg.leaf == k]
                if len(sel) < p.min_leaf_points:
                    continue
                cloud.cls[sel] = PointClass.LEAF
                cloud.leaf_id[sel] = next_id
                data.leaves[next_id] = Leaf(
                    id=next_id, n_points=len(sel), midrib_m=np.asarray(midrib, float)[::-1].copy()
                )
                next_id += 1
        if not data.leaves:
            ctx.warn(
                "no leaf was found in any cluster; check the scale and that the cloud holds plants", code="no_leaves"
            )
        return data
