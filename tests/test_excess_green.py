"""ground.excess_green: excess-green index, Otsu threshold, replace and refine modes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laiflow.cloud import Cloud, PointClass
from laiflow.errors import StageError
from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData
from laiflow.geometry.filters.colour import excess_green, otsu_threshold
from laiflow.stages.colour import BROWN_FIELD, ExcessGreen
from laiflow.stages.ground import RansacPlane

SOIL_RGB = np.array([0.45, 0.35, 0.25])
LEAF_RGB = np.array([0.22, 0.50, 0.15])


@pytest.mark.parametrize(
    "rgb, exg",
    [
        ([0.0, 1.0, 0.0], 2.0),
        ([1.0, 0.0, 0.0], -1.0),
        ([0.5, 0.5, 0.5], 0.0),
        ([0.0, 0.0, 0.0], 0.0),
        ([60, 120, 20], 2 * 0.6 - 0.3 - 0.1),
    ],
)
def test_excess_green_values(rgb: list[float], exg: float) -> None:
    assert excess_green(np.array([rgb], float))[0] == pytest.approx(exg)


@given(st.floats(0.01, 1e4), st.integers(0, 2**31))
@settings(max_examples=30, deadline=None)
def test_excess_green_ignores_brightness(k: float, seed: int) -> None:
    c = np.random.default_rng(seed).uniform(0.01, 1, (20, 3))
    np.testing.assert_allclose(excess_green(k * c), excess_green(c), atol=1e-12)


@pytest.mark.parametrize("lo, hi, frac", [(-0.1, 0.4, 0.5), (0.0, 0.25, 0.2), (0.05, 0.6, 0.85)])
def test_otsu_splits_two_modes(lo: float, hi: float, frac: float) -> None:
    rng = np.random.default_rng(int(100 * hi))
    n = 5000
    m = int(frac * n)
    v = np.r_[rng.normal(lo, 0.02, n - m), rng.normal(hi, 0.02, m)]
    t, sep = otsu_threshold(v)
    assert lo + 0.05 < t < hi - 0.05
    assert sep == pytest.approx(hi - lo, abs=0.02)
    assert otsu_threshold(np.full(10, 0.3)) == (0.3, 0.0)


def scene(seed: int, *, bumps: float = 0.0, colours: bool = True, unit: float = 1.0):
    """Soil (brown) 1.5 x 1.5 m, possibly bumpy, with three green plants; truth is_soil."""
    rng = np.random.default_rng(seed)
    ns = 15000
    xy = rng.uniform(-0.75, 0.75, (ns, 2))
    z = bumps * np.sin(5 * xy[:, 0]) * np.cos(4 * xy[:, 1])
    soil = np.column_stack([xy, z])
    plants = []
    for c in rng.uniform(-0.5, 0.5, (3, 2)):
        m = 3000
        t = rng.uniform(0, 1, m)
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        # a leaf starting at the soil surface (touching it) rising outwards, plus a stem
        leaf = np.column_stack([c[0] + 0.3 * t * d[0], c[1] + 0.3 * t * d[1], 0.004 + 0.3 * t])
        leaf[:, :2] += rng.normal(0, 0.02, (m, 2))
        stem = np.column_stack(
            [c[0] + rng.normal(0, 0.005, m // 2), c[1] + rng.normal(0, 0.005, m // 2), rng.uniform(0.003, 0.6, m // 2)]
        )
        plants += [leaf, stem]
    pts = np.concatenate([soil, *plants])
    truth = np.r_[np.ones(ns, bool), np.zeros(len(pts) - ns, bool)]
    col = np.where(truth[:, None], SOIL_RGB, LEAF_RGB) * rng.uniform(0.4, 1.0, (len(pts), 1))  # shading
    col = np.clip(col * (1 + rng.normal(0, 0.05, col.shape)), 0, 1)
    return Cloud(pts / unit, colors=col if colours else None), truth


def ctx(stage_id: str = "ground.excess_green") -> RunContext:
    return RunContext(options=RunOptions(seed=3), stage_id=stage_id)


@pytest.mark.parametrize("seed, bumps, unit", [(0, 0.0, 1.0), (1, 0.05, 1.0), (2, 0.03, 0.001)])
def test_replace_labels_soil_by_colour(seed: int, bumps: float, unit: float) -> None:
    cloud, truth = scene(seed, bumps=bumps, unit=unit)
    out = ExcessGreen().run(FlowData(cloud=cloud), ctx())
    got = out.cloud.cls == PointClass.GROUND
    assert (got == truth).mean() > 0.995
    g = out.ground
    assert g.found and g.normal[2] > 0.99
    assert abs(g.offset) * unit < 0.01 + bumps


def test_replace_beats_the_plane_on_bumpy_soil() -> None:
    cloud, truth = scene(4, bumps=0.05)
    colour = ExcessGreen().run(FlowData(cloud=cloud), ctx()).cloud.cls == PointClass.GROUND
    cloud2, _ = scene(4, bumps=0.05)
    plane = RansacPlane().run(FlowData(cloud=cloud2), ctx("g")).cloud.cls == PointClass.GROUND
    assert (colour == truth).mean() > (plane == truth).mean() + 0.04


def test_refine_frees_green_near_the_plane_and_flags_brown_far_above() -> None:
    cloud, truth = scene(5)
    # a dead (brown) leaf hanging 0.3 m above the soil
    rng = np.random.default_rng(0)
    dead = np.column_stack([rng.uniform(0.1, 0.3, 400), rng.uniform(0.1, 0.15, 400), np.full(400, 0.3)])
    pts = np.concatenate([cloud.points, dead])
    cols = np.concatenate([cloud.colors, np.tile(SOIL_RGB, (400, 1))])
    data = FlowData(cloud=Cloud(pts, colors=cols))
    truth = np.r_[truth, np.zeros(400, bool)]
    c = ctx()
    data = RansacPlane().run(data, ctx("ground.ransac_plane"))
    plane_soil = data.cloud.cls == PointClass.GROUND
    green_on_plane = plane_soil & ~truth
    assert green_on_plane.sum() > 50  # the plane alone takes the leaf bases as soil
    out = ExcessGreen(ExcessGreen.Params(mode="refine")).run(data, c)
    got = out.cloud.cls == PointClass.GROUND
    assert not got[green_on_plane].any()
    assert (got == truth).mean() > (plane_soil == truth).mean()
    flag = out.cloud.fields[BROWN_FIELD].astype(bool)
    assert flag[-400:].all() and not flag[:-400].any()
    assert out.cloud.cls[-400:].tolist() == [PointClass.UNASSIGNED] * 400
    assert any(w["code"] == "brown_plant" for w in c.warnings)


def test_no_colours_is_a_clear_error() -> None:
    cloud, _ = scene(6, colours=False)
    with pytest.raises(StageError, match=r"no RGB.*ground\.ransac_plane") as info:
        ExcessGreen().run(FlowData(cloud=cloud), ctx())
    assert "\n" not in str(info.value)


def test_refine_without_a_plane_is_a_clear_error() -> None:
    cloud, _ = scene(7)
    with pytest.raises(StageError, match="ransac_plane before it"):
        ExcessGreen(ExcessGreen.Params(mode="refine")).run(FlowData(cloud=cloud), ctx())


def test_grey_cloud_does_not_pretend() -> None:
    cloud, _ = scene(8)
    cloud.colors[:] = 0.5
    with pytest.raises(StageError, match="do not separate"):
        ExcessGreen().run(FlowData(cloud=cloud), ctx())


def test_explicit_threshold_and_inputs_untouched() -> None:
    cloud, truth = scene(9)
    before = cloud.points.copy(), cloud.colors.copy()
    out = ExcessGreen(ExcessGreen.Params(threshold=0.35)).run(FlowData(cloud=cloud), ctx())
    assert ((out.cloud.cls == PointClass.GROUND) == truth).mean() > 0.995
    assert np.array_equal(cloud.points, before[0]) and np.array_equal(cloud.colors, before[1])


def test_replace_takes_a_given_soil_plane_and_what_lies_below_it_is_ground() -> None:
    """laiflow.run's second pass over a potted plant: the soil at the rim, the pot below it ground."""
    cloud, truth = scene(5)
    rng = np.random.default_rng(5)
    pot = np.c_[rng.uniform(-0.1, 0.1, (800, 2)), rng.uniform(-0.2, -0.05, 800)]  # green or not
    pts = np.r_[cloud.points, pot]
    col = np.r_[cloud.colors, np.where(rng.random((800, 1)) < 0.5, LEAF_RGB, SOIL_RGB)]
    plane = (0.0, 0.0, 1.0, 0.002)  # the soil 2 mm lower than the scene's
    given = RunContext(options=RunOptions(seed=3, soil_plane=plane), stage_id="ground.excess_green")
    out = ExcessGreen().run(FlowData(cloud=Cloud(pts, colors=col)), given)
    assert [*out.ground.normal, out.ground.offset] == list(plane) and out.ground.found
    cls = out.cloud.cls
    assert (cls[len(truth) :] == PointClass.GROUND).all()
    assert ((cls[: len(truth)] == PointClass.GROUND) == truth).mean() > 0.995
