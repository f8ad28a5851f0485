"""Plant height from the soil at the stem foot, not from the mean soil plane (Eq. 8's h_reconstructed)."""

from __future__ import annotations

import numpy as np
import pytest

import laiflow
from laiflow.geometry.scale.height import (
    heights_above_plane,
    highest_supported_index,
    soil_height_at_foot,
    soil_level_near,
    soil_levels_near,
)
from laiflow.synth import make_scene

STEP = 0.004  # m, sampling of the toy scenes


def _soil(rng, *, mound_at=(0.0, 0.0), mound_m=0.02, width_m=0.08):
    g = np.mgrid[-0.5:0.8:STEP, -0.4:0.4:STEP].reshape(2, -1).T
    g = g + rng.uniform(-STEP / 4, STEP / 4, g.shape)
    z = mound_m * np.exp(-np.sum((g - mound_at) ** 2, axis=1) / (2 * width_m**2))
    return np.c_[g, z]


def _plant(foot, height, *, arch_dx):
    """A stem from `foot` up to 40 % of `height`, then a leaf arching to the top at `height` and drooping."""
    t = np.arange(0, 0.4 * height, STEP / 2)
    stem = np.c_[np.full_like(t, foot[0]), np.full_like(t, foot[1]), foot[2] + t]
    s = np.linspace(0, 1, 400)
    x = foot[0] + arch_dx * 2 * s
    z = foot[2] + 0.4 * height + 0.6 * height * np.sin(np.pi * s * 0.8)
    leaf = np.concatenate([np.c_[x, np.full_like(x, foot[1] + w), z] for w in np.arange(-0.02, 0.021, STEP)])
    return np.concatenate([stem, leaf])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_soil_at_the_tallest_plants_own_foot_is_read(seed):
    rng = np.random.default_rng(seed)
    soil = _soil(rng)
    mound = 0.02  # m under plant A's foot at the origin
    a = _plant((0.0, 0.0, mound), 0.55, arch_dx=0.12)  # tallest, stands on the mound
    b = _plant((0.35, 0.0, 0.0), 0.40, arch_dx=-0.12)  # its leaf reaches back over A's foot in plan
    pts = np.concatenate([a, b])
    n, off = np.array([0.0, 0.0, 1.0]), 0.0
    h = heights_above_plane(pts, normal=n, offset=off)
    top = highest_supported_index(pts, h, radius=4 * STEP)
    assert top < len(a)
    level, foot = soil_height_at_foot(
        pts, h, top=top, soil_points=soil, soil_heights=soil[:, 2], normal=n, spacing=STEP / 2
    )
    assert np.hypot(*foot[:2]) < 0.03  # A's foot, not B's
    assert level == pytest.approx(0.017, abs=0.004)  # median of the mound within 0.1 H = 5.5 cm of the foot
    # the height a ruler gives, from the soil at the foot
    assert h[top] - level == pytest.approx(0.55 + mound - 0.017, abs=0.004)


def test_the_foot_of_the_lower_plant_on_flat_soil_reads_zero():
    rng = np.random.default_rng(3)
    soil = _soil(rng)
    b = _plant((0.35, 0.0, 0.0), 0.40, arch_dx=-0.12)
    h = b[:, 2]
    level, foot = soil_height_at_foot(
        b,
        h,
        top=int(np.argmax(h)),
        soil_points=soil,
        soil_heights=soil[:, 2],
        normal=np.array([0.0, 0.0, 1.0]),
        spacing=STEP / 2,
    )
    assert abs(foot[0] - 0.35) < 0.03
    assert abs(level) < 0.002


@pytest.mark.parametrize("case", ["no soil", "soil far away"])
def test_no_soil_near_the_foot_falls_back_to_the_plane(case):
    b = _plant((0.0, 0.0, 0.0), 0.40, arch_dx=0.1)
    soil = np.zeros((0, 3)) if case == "no soil" else np.array([[5.0 + i * 0.01, 5.0, 0.3] for i in range(50)])
    level, _ = soil_height_at_foot(
        b,
        b[:, 2],
        top=int(np.argmax(b[:, 2])),
        soil_points=soil,
        soil_heights=soil[:, 2],
        normal=np.array([0.0, 0.0, 1.0]),
        spacing=STEP / 2,
    )
    assert level == 0.0


def test_foot_is_invariant_to_rotation_and_units():
    rng = np.random.default_rng(4)
    soil = _soil(rng)
    a = _plant((0.0, 0.0, 0.02), 0.55, arch_dx=0.12)
    ang = np.radians(25.0)
    rot = np.array([[1, 0, 0], [0, np.cos(ang), -np.sin(ang)], [0, np.sin(ang), np.cos(ang)]])
    k = 1000.0  # millimetres
    out = []
    for scale, r in ((1.0, np.eye(3)), (k, rot)):
        p, s = scale * a @ r.T, scale * soil @ r.T
        nn = r @ [0.0, 0.0, 1.0]
        h = heights_above_plane(p, normal=nn, offset=0.0)
        level, _ = soil_height_at_foot(
            p,
            h,
            top=int(np.argmax(h)),
            soil_points=s,
            soil_heights=heights_above_plane(s, normal=nn, offset=0.0),
            normal=nn,
            spacing=scale * STEP / 2,
        )
        out.append(level / scale)
    assert out[1] == pytest.approx(out[0], abs=1e-4)


def test_scene_on_a_mound_gets_its_scale_from_the_foot():
    # exp1 seed 4: the plant stands 1.5 cm above the mean soil plane (rough soil);
    # measured: scale error -3.4 % from the plane, -1.3 % from the foot
    sc = make_scene(layout="exp1", seed=4)
    h = sc.truth["tallest_plant_height_m"]
    s_true = 1.0 / sc.truth["scale_units_per_m"]
    stages = ["ground.ransac_plane", "denoise.statistical_outlier", "scale.plant_height"]
    errs = {}
    for from_foot in (True, False):
        flow = {"laiflow": 1, "name": "scale-only", "stages": [{"type": t} for t in stages]}
        flow["stages"][-1]["from_foot"] = from_foot
        res = laiflow.run(sc.cloud.input_points, flow, plant_height=h, progress=False)
        errs[from_foot] = res.data["scale_m_per_unit"] / s_true - 1
    assert abs(errs[False]) > 0.025
    assert abs(errs[True]) < 0.018


@pytest.mark.parametrize("seed", [0, 1])
def test_soil_level_near_reads_the_mound_in_plan_and_ignores_far_soil(seed):
    from laiflow.geometry.scale.height import soil_level_near

    soil = _soil(np.random.default_rng(seed), mound_at=(0.3, 0.0), mound_m=0.02, width_m=0.08)
    up = np.array([0.0, 0.0, 1.0])
    on = soil_level_near(np.array([0.3, 0.0, 0.0]), soil, soil[:, 2], normal=up, radius=0.03)
    off = soil_level_near(np.array([-0.3, 0.0, 0.0]), soil, soil[:, 2], normal=up, radius=0.03)
    assert on == pytest.approx(0.0187, abs=0.001)  # median of the Gaussian mound over a 3 cm disc
    assert abs(off) < 1e-4
    # a 'level' larger than the radius is no soil relief: the plane is kept
    assert soil_level_near(np.array([0.3, 0.0, 0.0]), soil, soil[:, 2] + 1.0, normal=up, radius=0.03) == 0.0


def test_plant_heights_come_from_each_plants_own_foot():
    sc = make_scene(layout="exp1", seed=4)  # the plant stands 1.5 cm above the mean soil plane
    h = sc.truth["tallest_plant_height_m"]
    got = {}
    for ff in ("true", "false"):
        res = laiflow.run(
            sc.cloud.input_points, "laiflow", plant_height=h, progress=False, overrides=[f"traits.plant.from_foot={ff}"]
        )
        got[ff] = res.data["plants"][0]["height_m"]
    assert got["true"] == pytest.approx(h, rel=0.02)
    assert got["false"] - got["true"] > 0.005  # from the plane it stands on the mound


def test_soil_levels_near_is_soil_level_near_at_every_place():
    # one tree for all places (of the soil near any of them) must answer as one query per place
    rng = np.random.default_rng(4)
    xy = rng.uniform(-1, 1, (20000, 2))
    soil = np.c_[xy, 0.02 * np.sin(6 * xy[:, 0]) + 0.003 * rng.standard_normal(len(xy))]
    heights = soil[:, 2]
    places = np.c_[rng.uniform(-1.2, 1.2, (25, 2)), np.zeros(25)]
    places[0] = [5.0, 5.0, 0.0]  # no soil near it
    radius = rng.uniform(0.02, 0.2, 25)
    radius[1] = 0.0
    n = np.array([0.0, 0.0, 1.0])
    got = soil_levels_near(places, soil, heights, normal=n, radius=radius)
    want = [
        soil_level_near(p, soil, heights, normal=n, radius=float(r)) if r > 0 else 0.0 for p, r in zip(places, radius)
    ]
    assert got == pytest.approx(want, abs=1e-12)
    assert got[0] == 0.0 and np.count_nonzero(got) > 15


@pytest.mark.parametrize("cells", [None, 0])
def test_soil_levels_near_is_the_median_of_the_soil_within_each_radius(cells, monkeypatch):
    """Against brute force, on a field's many places, with soil at their radii, given the soil or
    read from a whole cloud; ``cells=0`` forces the tree query that places spread too far apart for
    the grid get."""
    from laiflow.geometry.scale import height as scale

    if cells is not None:
        monkeypatch.setattr(scale, "NEAR_GRID_CELLS", cells)
    rng = np.random.default_rng(11)
    places = np.c_[
        np.stack(np.meshgrid(np.arange(12) * 0.4, np.arange(15) * 0.5), -1).reshape(-1, 2)
        + rng.normal(0, 0.02, (180, 2)),
        np.zeros(180),
    ]
    radius = rng.uniform(0.05, 0.15, len(places))
    xy = rng.uniform([-0.5, -0.5], [5.0, 7.5], (150000, 2))
    # soil just inside each place's radius, and just outside it (on it, rounding decides)
    ang = rng.uniform(0, 2 * np.pi, 180)
    ring = places[:, :2] + 0.99999 * radius[:, None] * np.c_[np.cos(ang), np.sin(ang)]
    out = places[:, :2] + 1.00001 * radius[:, None] * np.c_[np.cos(ang + 1), np.sin(ang + 1)]
    xy = np.concatenate([xy, ring, out])
    soil = np.c_[xy, 0.01 * np.sin(5 * xy[:, 1]) + 0.002 * rng.standard_normal(len(xy))]
    n = np.array([0.0, 0.0, 1.0])
    got = soil_levels_near(places, soil, soil[:, 2], normal=n, radius=radius)
    want = np.zeros(len(places))
    for k, (p, r) in enumerate(zip(places, radius)):
        d = np.hypot(*(xy - p[:2]).T)
        near = d <= r
        if near.sum() >= 10:
            level = float(np.median(soil[near, 2]))
            want[k] = level if abs(level) <= r else 0.0
    assert np.count_nonzero(want) > 170
    assert got == pytest.approx(want, abs=1e-12)
    # the same soil read in place from a whole cloud in millimetres, among plant rows, plane 5 mm off
    from laiflow.geometry.scale.height import cloud_soil_levels_near

    plants = np.c_[rng.uniform([-0.5, -0.5], [5.0, 7.5], (40000, 2)), rng.uniform(0.0, 0.8, 40000)]
    cloud = np.concatenate([soil, plants]) * 1000.0 - [0.0, 0.0, 5.0]
    cls = np.concatenate([np.zeros(len(soil), np.uint8), np.full(len(plants), 2, np.uint8)])
    mix = rng.permutation(len(cloud))
    got = cloud_soil_levels_near(places, cloud[mix], cls[mix], 0, scale=0.001, normal=n, offset=5.0, radius=radius)
    assert got == pytest.approx(want, abs=1e-12)
