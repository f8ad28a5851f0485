"""voxel.downsample: the grid reduction, expanding labels back, and the stage in a flow."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from laiflow.cloud import Cloud, PointClass
from laiflow.errors import StageError
from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData
from laiflow.geometry._core.voxel import count_voxels, expand_labels, voxel_downsample, voxel_index
from laiflow.stages.cluster import Euclidean
from laiflow.stages.denoise import StatisticalOutlier
from laiflow.stages.ground import RansacPlane
from laiflow.stages.scale import PlantHeight
from laiflow.stages.voxel import STATE_KEY, VoxelDownsample, restore_full_cloud


def lattice(shape: tuple[int, int, int], step: float) -> np.ndarray:
    g = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    return (g + 0.5) * step


@pytest.mark.parametrize(
    "shape, step, factor, n_voxels, per_voxel",
    [
        ((4, 4, 4), 0.01, 2, 8, 8),
        ((6, 3, 3), 0.5, 3, 2, 27),
        ((5, 5, 1), 1.0, 1, 25, 1),
        ((8, 4, 4), 2e-3, 4, 2, 64),
    ],
)
def test_lattice_counts_and_centroids(shape, step, factor, n_voxels, per_voxel):
    pts = lattice(shape, step)
    red = voxel_downsample(pts, voxel_size=factor * step, origin=np.zeros(3))
    assert len(red.points) == n_voxels
    np.testing.assert_array_equal(red.counts, per_voxel)
    # The centroid of a full block of lattice points is the block centre.
    key = np.floor(red.points / (factor * step))
    np.testing.assert_allclose(red.points, (key + 0.5) * factor * step, atol=1e-12)
    np.testing.assert_array_equal(np.bincount(red.inverse), red.counts)


def test_nearest_keeps_input_points_and_is_closest():
    rng = np.random.default_rng(7)
    pts = rng.uniform(0, 1, (5000, 3))
    red = voxel_downsample(pts, voxel_size=0.1, representative="nearest")
    np.testing.assert_array_equal(red.points, pts[red.representative])
    np.testing.assert_array_equal(red.inverse[red.representative], np.arange(len(red.points)))
    cen = voxel_downsample(pts, voxel_size=0.1)
    d = np.linalg.norm(pts - cen.points[cen.inverse], axis=1)
    # No point of a voxel is nearer to its centroid than the chosen one.
    best = np.full(len(cen.points), np.inf)
    np.minimum.at(best, cen.inverse, d)
    np.testing.assert_allclose(d[red.representative], best, rtol=0, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(
    pts=arrays(
        np.float64, st.tuples(st.integers(1, 300), st.just(3)), elements=st.floats(-50, 50, allow_nan=False, width=64)
    ),
    size=st.floats(0.05, 20),
    how=st.sampled_from(["centroid", "nearest"]),
)
def test_invariants(pts, size, how):
    before = pts.copy()
    red = voxel_downsample(pts, voxel_size=size, representative=how)
    np.testing.assert_array_equal(pts, before)  # input never mutated
    assert red.inverse.shape == (len(pts),) and red.counts.sum() == len(pts)
    assert (red.counts > 0).all()
    # Every point is within a voxel diagonal of its representative.
    dist = np.linalg.norm(pts - red.points[red.inverse], axis=1)
    assert (dist <= np.sqrt(3) * size * (1 + 1e-9) + 1e-9).all()
    # Points share a voxel exactly when they share a grid cell.
    cell = np.floor((pts - pts.min(axis=0)) / size).astype(np.int64)
    _, ref = np.unique(cell, axis=0, return_inverse=True)
    np.testing.assert_array_equal(red.inverse, ref.reshape(-1))


@settings(max_examples=40, deadline=None)
@given(
    pts=arrays(
        np.float64, st.tuples(st.integers(1, 300), st.just(3)), elements=st.floats(-50, 50, allow_nan=False, width=64)
    ),
    size=st.floats(1e-9, 20),
)
def test_count_voxels_is_voxel_index_s_count(pts, size):
    """The budget's refinements count voxels without numbering them: the same count (the row-key path too)."""
    assert count_voxels(pts, voxel_size=size) == voxel_index(pts, voxel_size=size)[1]


@settings(max_examples=40, deadline=None)
@given(
    pts=arrays(
        np.float64, st.tuples(st.integers(1, 300), st.just(3)), elements=st.sampled_from([0.0, 0.25, 0.5, 1.0, 3.0])
    ),
    size=st.sampled_from([0.3, 1.0, 2.0]),
)
def test_nearest_row_is_the_lexsort_s(pts, size):
    """Each voxel's representative: least distance to the centroid, ties (repeated points) to the lower row."""
    red = voxel_downsample(pts, voxel_size=size)
    d2 = ((pts - red.points[red.inverse]) ** 2).sum(axis=1)
    order = np.lexsort((np.arange(len(pts)), d2, red.inverse))
    starts = np.concatenate(([0], np.cumsum(red.counts)[:-1]))
    np.testing.assert_array_equal(red.representative, order[starts])


def test_budget_refinements_reduce_once_at_the_size_they_reach(monkeypatch):
    """voxel.downsample reduces the cloud once, at the voxel size the counted refinements reach."""
    import laiflow.geometry._core.voxel as vox

    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(0, 1, 50_000), rng.uniform(0, 1, 50_000), np.zeros(50_000)]
    sizes = []
    real = vox.voxel_downsample
    monkeypatch.setattr(vox, "voxel_downsample", lambda *a, **k: sizes.append(k["voxel_size"]) or real(*a, **k))
    stage = VoxelDownsample(VoxelDownsample.Params(size_spacing=1.0, max_points=5_000))
    out = stage.run(FlowData(cloud=Cloud.from_input(pts)), RunContext())
    assert len(sizes) == 1 and len(out.cloud) == count_voxels(pts, voxel_size=sizes[0]) <= 1.1 * 5_000


def test_voxel_index_rejects_bad_size():
    with pytest.raises(ValueError, match="voxel_size"):
        voxel_index(np.zeros((3, 3)), voxel_size=0.0)
    with pytest.raises(ValueError, match="voxel_size"):
        count_voxels(np.zeros((0, 3)), voxel_size=-1.0)
    assert count_voxels(np.zeros((0, 3)), voxel_size=1.0) == 0
    inv, m = voxel_index(np.zeros((0, 3)), voxel_size=1.0)
    assert inv.shape == (0,) and m == 0


def test_expand_labels_round_trip_and_validation():
    rng = np.random.default_rng(3)
    full = Cloud(points=rng.uniform(0, 1, (400, 3)))
    red = voxel_downsample(full.points, voxel_size=0.25)
    small = Cloud(points=red.points)
    small.cls[:] = rng.integers(0, 5, len(small))
    small.leaf_id[:] = rng.integers(-1, 9, len(small))
    small.plant_id[:] = rng.integers(-1, 3, len(small))
    out = expand_labels(full, small, red.inverse)
    assert out is not full and (full.cls == PointClass.UNASSIGNED).all()
    for name in ("cls", "leaf_id", "plant_id"):
        np.testing.assert_array_equal(getattr(out, name), getattr(small, name)[red.inverse])
    np.testing.assert_array_equal(out.points, full.points)
    with pytest.raises(ValueError, match="one voxel per full row"):
        expand_labels(full, small, red.inverse[:-1])
    with pytest.raises(ValueError, match="outside"):
        expand_labels(full, small, red.inverse + len(small))


def scene(seed: int, n_soil: int = 12000, per_plant: int = 2500) -> np.ndarray:
    """A noisy soil plane (1.2 m square) plus three vertical strips 0.6-0.9 m tall, metres."""
    rng = np.random.default_rng(seed)
    soil = np.c_[rng.uniform(0, 1.2, (n_soil, 2)), rng.normal(0, 0.002, n_soil)]
    parts = [soil]
    for i in range(3):
        h = rng.uniform(0.6, 0.9)
        z = rng.uniform(0.02, h, per_plant)
        x = 0.3 + 0.3 * i + rng.uniform(-0.02, 0.02, per_plant)
        y = 0.6 + rng.uniform(-0.06, 0.06, per_plant) * z
        parts.append(np.c_[x, y, z])
    return np.concatenate(parts)


def run_stages(stages, cloud: Cloud, options: RunOptions) -> FlowData:
    """What laiflow.flow.runner does: the stages, then the finalizers they registered."""
    ctx = RunContext(options=options)
    data = FlowData(cloud=cloud)
    for s in stages:
        ctx.stage_id = s.id
        data = s.run(data, ctx)
    for finish in reversed(data.finalizers):
        data = finish(data)
    return data


PLAIN = [RansacPlane(), StatisticalOutlier(), PlantHeight(), Euclidean()]


@pytest.mark.parametrize("seed", [0, 11])
def test_stage_in_a_flow_labels_every_row_like_full_resolution(seed):
    pts = scene(seed)
    opts = RunOptions(scale_m_per_unit=1.0)
    full = run_stages(PLAIN, Cloud.from_input(pts), opts)
    vox = VoxelDownsample(VoxelDownsample.Params(size_spacing=2.5))
    reduced = run_stages([vox, *PLAIN], Cloud.from_input(pts), opts)
    assert STATE_KEY not in reduced.metrics
    info = reduced.metrics["voxel"]
    assert info["n_input_points"] == len(pts) and info["n_voxels"] < 0.6 * len(pts)
    assert len(reduced.cloud) == len(pts) and reduced.clusters.shape == (len(pts),)
    np.testing.assert_array_equal(reduced.cloud.row_index, np.arange(len(pts)))
    ground_full = full.cloud.cls == PointClass.GROUND
    ground_vox = reduced.cloud.cls == PointClass.GROUND
    assert (ground_full == ground_vox).mean() > 0.97
    # The soil truth: z within a few mm of 0.
    truth = np.abs(pts[:, 2]) < 0.01
    assert (ground_vox == truth).mean() > 0.97
    assert reduced.clusters.max() == full.clusters.max() == 2
    np.testing.assert_allclose(reduced.ground.normal, full.ground.normal, atol=0.01)


def test_size_in_metres_and_units():
    pts = scene(5)
    mm = Cloud.from_input(pts * 1000.0)
    ctx = RunContext(options=RunOptions(scale_m_per_unit=0.001))
    data = VoxelDownsample(VoxelDownsample.Params(size_m=0.02)).run(FlowData(cloud=mm), ctx)
    assert data.metrics["voxel"]["voxel_size_units"] == pytest.approx(20.0)
    ref = voxel_downsample(pts, voxel_size=0.02)
    assert len(data.cloud) == len(ref.points)
    with pytest.raises(StageError, match="size_m needs the input units"):
        VoxelDownsample(VoxelDownsample.Params(size_m=0.02)).run(
            FlowData(cloud=Cloud.from_input(pts)), RunContext(options=RunOptions(plant_height_m=0.8))
        )


def test_small_cloud_untouched_and_two_stages_compose():
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 1, (3000, 3))
    cloud = Cloud.from_input(pts, colors=rng.uniform(0, 1, (3000, 3)), fields={"intensity": np.arange(3000)})
    ctx = RunContext()
    keep = VoxelDownsample(VoxelDownsample.Params(min_points=10_000)).run(FlowData(cloud=cloud), ctx)
    assert keep.cloud is cloud and STATE_KEY not in keep.metrics
    a = VoxelDownsample(VoxelDownsample.Params(size_m=0.1, representative="nearest"))
    b = VoxelDownsample(VoxelDownsample.Params(size_m=0.25), id="coarse")
    data = b.run(a.run(FlowData(cloud=cloud), ctx), ctx)
    small = data.cloud
    assert len(small) == len(
        voxel_downsample(voxel_downsample(pts, voxel_size=0.1, representative="nearest").points, voxel_size=0.25).points
    )
    assert small.fields["intensity"].shape == (len(small),) and (small.colors >= 0).all() and (small.colors <= 1).all()
    small.cls[:] = np.arange(len(small)) % 5
    out = restore_full_cloud(data)
    assert out.cloud.points is cloud.points and len(out.cloud) == 3000
    # Each full row carries its coarse voxel's label.
    assert STATE_KEY not in out.metrics
    first = voxel_downsample(pts, voxel_size=0.1, representative="nearest")
    second = voxel_downsample(first.points, voxel_size=0.25)
    np.testing.assert_array_equal(out.cloud.cls, (np.arange(len(small)) % 5)[second.inverse[first.inverse]])


def test_through_laiflow_run_every_input_row_is_labelled(tmp_path):
    from laiflow.api import run
    from laiflow.io import read, write

    pts = scene(21)
    path = tmp_path / "plot.ply"
    write(Cloud(points=pts), path)
    flow = tmp_path / "flow.yaml"
    flow.write_text(
        "laiflow: 1\nname: vox\nstages:\n  - {type: voxel.downsample, size_spacing: 2.5}\n"
        "  - type: ground.ransac_plane\n  - type: denoise.statistical_outlier\n"
        "  - type: scale.plant_height\n  - type: cluster.euclidean\n",
        encoding="utf-8",
    )
    result = run(path, str(flow), scale=1.0, progress=False)
    assert len(result.cloud) == len(pts) and sum(result.data["point_classes"].values()) == len(pts)
    ground = result.cloud.cls == PointClass.GROUND
    assert (ground == (np.abs(pts[:, 2]) < 0.01)).mean() > 0.97
    result.write(tmp_path / "out")
    back = read(tmp_path / "out" / "segmented.ply")
    assert len(back) == len(pts)
    np.testing.assert_allclose(back.points + back.offset, pts, atol=1e-9)


def test_max_points_budget_is_reached():
    from laiflow.cloud import Cloud
    from laiflow.flow.context import RunContext
    from laiflow.flow.data import FlowData
    from laiflow.stages.voxel import VoxelDownsample

    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(0, 1, 200_000), rng.uniform(0, 1, 200_000), np.zeros(200_000)]
    data = FlowData(cloud=Cloud.from_input(pts))
    stage = VoxelDownsample(VoxelDownsample.Params(size_spacing=1.0, max_points=20_000))
    out = stage.run(data, RunContext())
    assert 14_000 <= len(out.cloud) <= 22_000
