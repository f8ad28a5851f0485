"""``plants.*`` stages: find each plant's stem base and give every leaf to one plant."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, Plant
from laiflow.geometry.thinning import WORK_POINTS
from laiflow.stages.base import Stage, StageParams, param
from laiflow.stages.segment import find_scene_stems


def leaf_owners(leaf_id: np.ndarray, plant_id: np.ndarray) -> dict[int, int]:
    """Most common plant of each leaf's rows (ties: the lower plant id), in one pass.

    Parameters
    ----------
    leaf_id, plant_id : (N,) ndarray of int
        Per-row labels, -1 for none; rows with either label -1 do not vote.

    Returns
    -------
    dict of int to int
        Leaf id to plant id, for every leaf with at least one voting row.
    """
    both = np.flatnonzero((leaf_id >= 0) & (plant_id >= 0))
    if not len(both):
        return {}
    n_pl = int(plant_id[both].max()) + 1
    pairs, votes = np.unique(leaf_id[both].astype(np.int64) * n_pl + plant_id[both], return_counts=True)
    leaf, plant = pairs // n_pl, pairs % n_pl
    best = np.lexsort((plant, -votes, leaf))
    first = best[np.r_[True, leaf[best][1:] != leaf[best][:-1]]]
    return dict(zip(leaf[first].tolist(), plant[first].tolist()))


class Stems(Stage):
    """Stem bases on the soil; each leaf goes whole to the plant its base connects to."""

    name = "plants.stems"
    version = "1.1"
    summary = "stem bases on the soil; every leaf assigned whole to the plant its attachment connects to"
    requires = ("cloud", "scale", "leaves")
    provides = ("plants",)

    class Params(StageParams):
        max_points: int | None = param(WORK_POINTS, "point budget of the plant graph: more leaf and stem points are thinned to one per voxel (the smallest voxel within the budget), every point taking its nearest kept point's plant; null uses every point", ge=1000)

    params: Params

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry.stems import assign_plants

        cloud = data.cloud
        stems = find_scene_stems(data)
        if not stems:
            ctx.warn("no stem base found; every leaf is given to one plant", code="no_stems")
        rows = np.flatnonzero((cloud.cls == PointClass.LEAF) | (cloud.cls == PointClass.STEM))
        if stems and len(rows):
            plant = assign_plants(data.metric(rows), cloud.leaf_id[rows], stems, spacing=data.spacing_m,
                                  max_points=self.params.max_points)
        else:
            plant = np.zeros(len(rows), dtype=np.int32)
        cloud.plant_id[rows] = plant
        data.plants = {}
        if stems:
            for i, s in enumerate(stems):
                data.plants[i] = Plant(id=i, base_m=np.asarray(s.base, float))
        elif len(rows):
            pts = data.metric(rows)
            data.plants[0] = Plant(id=0, base_m=pts[np.argmin(data.heights_m(rows))])
        owner = leaf_owners(cloud.leaf_id, cloud.plant_id)
        for leaf in data.leaves.values():
            leaf.plant_id = int(owner.get(leaf.id, -1))
        # Plants that received nothing are not plants (a stem-like clutter column).
        used = {l.plant_id for l in data.leaves.values()}
        data.plants = {k: v for k, v in data.plants.items() if k in used or not data.leaves}
        return data
