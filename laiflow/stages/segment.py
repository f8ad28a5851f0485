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
from laiflow.flow.data import ClusterSkeleton, FlowData, Leaf
from laiflow.geometry._core.thinning import GRAPH_POINTS, per_plant_budget
from laiflow.geometry.segment.leaves import LeafRules
from laiflow.geometry.segment.skf import SkfParams
from laiflow.geometry.segment.trunk import TrunkRules
from laiflow.stages.base import Stage, StageParams, param


class LevelSetSkeleton(Stage):
    """Geodesic level-set skeleton per cluster: endpoint, intersection and standard nodes."""

    name = "skeleton.level_set"
    version = "1.5"
    summary = "3D skeleton of each cluster from geodesic level sets rooted at the stem bases (Section III-B, Fig. 6)"
    requires = ("cloud", "scale", "clusters")
    provides = ("skeleton",)

    class Params(StageParams):
        bin_width_spacing: float | None = param(
            None,
            "geodesic level-set width, in measured point spacings (default: 6 surface samplings)",
            unit="spacing",
            gt=0,
        )
        graph_radius_spacing: float | None = param(
            None,
            "longest neighbourhood-graph edge, in surface samplings (default 4)",
            unit="spacing",
            gt=0,
        )
        max_points: int | None = param(
            GRAPH_POINTS,
            "point budget per plant of a cluster, past which it is skeletonised on a voxel thinning (null: all)",
            ge=1000,
        )
        normal_weight: float = param(
            3.0,
            "bend stretch w of the graph edges, 1 + w (1 - |n_i.n_j|), that shares a cluster out between its plants",
            ge=0,
        )

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.plants.stems import stems_in_cluster
        from laiflow.geometry.skeleton.level_sets import build_skeleton

        up, offset = data.metric_plane()
        spacing = data.spacing_m
        bw = None if self.params.bin_width_spacing is None else self.params.bin_width_spacing * spacing
        stems = data.scene_stems()
        data.skeletons = {}
        for c, rows in enumerate(ctx.progress(data.cluster_rows(), what="clusters")):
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
                max_points=per_plant_budget(self.params.max_points, len(mine)),
                normal_weight=self.params.normal_weight,
                **extra,
            )
            data.skeletons[c] = ClusterSkeleton(rows, sk)
        return data


class Skf(Stage):
    """Skeleton Kalman Filtering (Eqs. 2-6): midribs from skeleton tips become leaves."""

    name = "segment.skf"
    #: 1.6: no fragments joined into a leaf longer than 1.5 x its plant's height, and a free leaf is
    #: one leaf per arm leaving the stem (two leaves end to end, or the top two leaves, were one "leaf")
    version = "1.6"
    summary = (
        "leaves and stem of each cluster: smooth midribs followed from the skeleton endpoints by Skeleton "
        "Kalman Filtering (Eqs. 2-6)"
    )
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
            "shortest midrib counted as a leaf where its base end is away from the stem, in node spacings",
            unit="node spacing",
            gt=0,
        )
        max_skip: int = param(
            SkfParams.max_skip,
            "skeleton nodes a midrib may coast across where no node passes Eq. 6 (0: the paper's rule)",
            ge=0,
        )
        merge_fragments: bool = param(
            LeafRules.merge, "join leaf pieces whose midribs continue each other in line, end to end"
        )
        rounds: int = param(
            LeafRules.rounds,
            "SKF passes: 1 is the paper's, from the skeleton endpoints; 2 adds one from the nodes no leaf holds yet",
            ge=1,
        )
        leaf_base_reach: float = param(
            LeafRules.leaf_base_reach,
            "reach, in skeleton bin widths, within which stem points off the stem cylinder join the nearest leaf",
            unit="bin width",
            gt=0,
        )
        max_stub_length: float = param(
            LeafRules.max_stub_length,
            "midrib length, in node spacings, under which a stub bordering one other leaf joins it (0: keep stubs)",
            unit="node spacing",
            ge=0,
        )
        stem_top_offset: float = param(
            TrunkRules.stem_top_offset,
            "offset from the trunk's axis, in trunk half-widths, beyond which its top nodes are leaf (0: keep all)",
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
        up, offset = data.metric_plane()
        spacing = data.spacing_m
        cloud = data.cloud
        skf_params, trunk_rules, leaf_rules = self.options()
        data.leaves = {}
        next_id = 0
        for cs in ctx.progress(list(data.skeletons.values()), what="clusters"):
            rows = cs.rows
            seg = segment_leaves(
                data.metric(rows),
                cs.skeleton,
                up=up,
                offset=offset,
                spacing=spacing,
                skf_params=skf_params,
                trunk_rules=trunk_rules,
                leaf_rules=leaf_rules,
            )
            cloud.cls[rows[seg.stem]] = PointClass.STEM
            # each leaf's rows in ascending order, from one stable sort (not a pass over the cluster per leaf)
            order = np.argsort(seg.leaf, kind="stable")
            bounds = np.searchsorted(seg.leaf[order], np.arange(len(seg.midribs) + 1))
            for k, midrib in enumerate(seg.midribs):
                sel = rows[order[bounds[k] : bounds[k + 1]]]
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
                "no leaf was found in any cluster; check that the cloud holds plants and its scale (--plant-height "
                "or --scale)",
                code="no_leaves",
            )
        return data
