"""``voxel.*`` stages: work on one point per voxel, label every input row at the end.

:class:`VoxelDownsample` replaces ``data.cloud`` by a downsampled cloud and keeps
the full cloud and the row-to-voxel map in ``data.metrics[STATE_KEY]``;
:func:`restore_full_cloud`, registered in ``data.finalizers`` and so called by the
runner after the last stage, carries the labels back to every input row
(:func:`laiflow.geometry._core.voxel.expand_labels`), so the result still has one
labelled row per input row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from laiflow.cloud import Cloud
from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams, param

__all__ = ["STATE_KEY", "VoxelDownsample", "VoxelState", "restore_full_cloud"]

#: Where the stage keeps its :class:`VoxelState` in ``FlowData.metrics``.
STATE_KEY = "voxel.state"


@dataclass(frozen=True)
class VoxelState:
    """What :func:`restore_full_cloud` needs: the full cloud and each row's voxel."""

    full_cloud: Cloud
    inverse: np.ndarray
    voxel_size: float


def _reduce_cloud(
    cloud: Cloud, points: np.ndarray, rep: np.ndarray, inverse: np.ndarray, counts: np.ndarray, mean_colors: bool
) -> Cloud:
    """The downsampled cloud: representative points, attributes of the representative rows."""
    colors: np.ndarray | None = None
    if cloud.colors is not None:
        if mean_colors:
            m = len(points)
            colors = np.stack([np.bincount(inverse, weights=cloud.colors[:, a], minlength=m) for a in range(3)], axis=1)
            colors /= counts[:, None]
        else:
            colors = cloud.colors[rep]
    reduced = Cloud(
        points=points,
        offset=cloud.offset.copy(),
        colors=colors,
        normals=None if cloud.normals is None else cloud.normals[rep],
        fields={k: v[rep] for k, v in cloud.fields.items()},
        source=cloud.source,
        row_index=cast(np.ndarray, cloud.row_index)[rep],  # Cloud.__post_init__ fills it
        meta=dict(cloud.meta),
    )
    # Labels set by earlier stages survive (the representative's).
    reduced.cls[:] = cloud.cls[rep]
    reduced.leaf_id[:] = cloud.leaf_id[rep]
    reduced.plant_id[:] = cloud.plant_id[rep]
    return reduced


class VoxelDownsample(Stage):
    """Voxel-grid downsampling: later stages see one point per voxel, every row is labelled at the end."""

    name = "voxel.downsample"
    version = "1.0"
    summary = "voxel-grid downsampling for large clouds; labels are carried back to every input row"
    requires = ("cloud",)
    provides = ()
    changes_rows = True  # later stages see one row per voxel; restore_full_cloud maps them back

    class Params(StageParams):
        size_spacing: float = param(2.0, "voxel edge in multiples of the measured point spacing", unit="spacing", gt=0)
        size_m: float | None = param(
            None,
            "voxel edge in metres, instead of the spacing multiple (needs --scale or metric input)",
            unit="m",
            gt=0,
        )
        representative: Literal["centroid", "nearest"] = param(
            "centroid", "the voxel's point: the centroid of its points, or the input point nearest to it"
        )
        min_points: int = param(0, "clouds with fewer points are left as they are", ge=0)
        max_points: int | None = param(
            None,
            "point budget: the voxel is enlarged until about this many points remain (null: the voxel size alone)",
            ge=1000,
        )

    params: Params

    def _voxel_size(self, data: FlowData, ctx: RunContext) -> float:
        from laiflow.geometry._core.spacing import point_spacing

        p = self.params
        if p.size_m is None:
            return p.size_spacing * point_spacing(data.cloud.points, rng=ctx.rng())
        opts = ctx.options
        if opts.scale_m_per_unit is not None:
            return p.size_m / opts.scale_m_per_unit
        if opts.plant_height_m is not None:
            raise StageError(
                self.id,
                "size_m needs the input units, unknown before --plant-height scaling; "
                "give --scale, or use size_spacing instead",
            )
        return p.size_m  # no scale given: the input is taken to be in metres

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        from laiflow.geometry._core.voxel import count_voxels, voxel_downsample

        p = self.params
        cloud = data.cloud
        if len(cloud) < max(p.min_points, 2):
            ctx.info("%d points, fewer than min_points=%d: not downsampled", len(cloud), p.min_points)
            return data
        size = self._voxel_size(data, ctx)
        if p.max_points is not None:  # a few refinements reach the budget within ~10 %; only counted, reduced once
            n = count_voxels(cloud.points, voxel_size=size)
            for _ in range(4):
                if n <= 1.1 * p.max_points:
                    break
                size *= float(np.sqrt(n / p.max_points))
                n = count_voxels(cloud.points, voxel_size=size)
        red = voxel_downsample(cloud.points, voxel_size=size, representative=p.representative)
        reduced = _reduce_cloud(
            cloud, red.points, red.representative, red.inverse, red.counts, mean_colors=p.representative == "centroid"
        )
        prev = data.metrics.get(STATE_KEY)
        if isinstance(prev, VoxelState):  # a second voxel stage: compose the maps
            state = VoxelState(prev.full_cloud, red.inverse[prev.inverse], size)
        else:
            state = VoxelState(cloud, red.inverse, size)
        if data.clusters is not None and len(data.clusters) == len(cloud):
            data.clusters = data.clusters[red.representative]
        data.metrics[STATE_KEY] = state
        data.metrics["voxel"] = {
            "voxel_size_units": float(size),
            "n_input_points": len(state.full_cloud),
            "n_voxels": len(reduced),
        }
        data.cloud = reduced
        if restore_full_cloud not in data.finalizers:
            data.finalizers.append(restore_full_cloud)
        data.spacing = None  # later stages measure the spacing of the cloud they work on
        ctx.info("voxel %.4g units: %d -> %d points", size, len(cloud), len(reduced))
        return data


def restore_full_cloud(data: FlowData) -> FlowData:
    """Carry the labels of a downsampled run back to every input row.

    Runs once after the last stage, as a finalizer (a no-op when no voxel stage ran). The cloud
    becomes the full input cloud labelled from its voxels; ``clusters`` is expanded
    the same way and leaf point counts are recounted on the full cloud. The
    metric products (ground plane, leaves, areas) are already in the shared frame.
    """
    from laiflow.geometry._core.voxel import expand_labels

    state = data.metrics.pop(STATE_KEY, None)
    if not isinstance(state, VoxelState):
        return data
    reduced = data.cloud
    data.cloud = expand_labels(state.full_cloud, reduced, state.inverse)
    if data.clusters is not None and len(data.clusters) == len(reduced):
        data.clusters = data.clusters[state.inverse]
    if data.leaves:
        ids = data.cloud.leaf_id
        counts = np.bincount(ids[ids >= 0]) if (ids >= 0).any() else np.zeros(0, dtype=np.int64)
        for leaf in data.leaves.values():
            leaf.n_points = int(counts[leaf.id]) if 0 <= leaf.id < len(counts) else 0
    return data
