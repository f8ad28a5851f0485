"""A vertical sheet of leaves is not soil (issue #8).

Maize is distichous: the leaves of one plant have their midribs in one vertical plane,
and without ``up_hint`` RANSAC used to accept that plane as the soil of a plant cut out
of its pot (the plant then became one "leaf" of twice its area). Soil lies *in* its
plane; the blades of the leaf plane cross it. Every scene here has a known answer: the
cut-out scenes and the lone sheets have no soil, the scenes on soil have it at a known
plane. The cut-out seeds and the sheet seeds are ones the former code accepted as soil.
"""

from __future__ import annotations

import math
import re
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from laiflow.geometry._core.spacing import point_spacing
from laiflow.geometry.ground.acceptance import surface_alignment
from laiflow.geometry.ground.plane import fit_ground_plane
from laiflow.synth import make_scene
from laiflow.synth.leaf import LeafParams
from laiflow.synth.primitives import maize_blade

Z = np.array([0.0, 0.0, 1.0])


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0)))


def fit(points: np.ndarray, **kw):
    """The ground stage's call: threshold 3 measured point spacings."""
    return fit_ground_plane(points, threshold=3.0 * point_spacing(points), **kw)


def leaf_sheet(seed: int) -> np.ndarray:
    """One distichous plant without soil: a stem (radius 1 cm) and 12 maize blades alternating
    between azimuths 0 and 180 deg (+- 8 deg), i.e. midribs near the plane y = 0. (4000, 3) metres."""
    return _leaf_sheet(seed).copy()


@cache
def _leaf_sheet(seed: int, n: int = 4000, *, n_leaves: int = 12, height: float = 1.5) -> np.ndarray:
    gen = np.random.default_rng(seed)
    n_stem = n // 6
    h, a = gen.uniform(0.0, height, n_stem), gen.uniform(0.0, 2 * np.pi, n_stem)
    parts = [np.c_[0.01 * np.cos(a), 0.01 * np.sin(a), h]]
    per = (n - n_stem) // n_leaves
    for i in range(n_leaves):
        p = LeafParams(
            origin=(0.0, 0.0, height * (0.15 + 0.7 * i / (n_leaves - 1))),
            azimuth_deg=180.0 * (i % 2) + gen.uniform(-8.0, 8.0),
            length_m=gen.uniform(0.5, 0.8),
            max_width_m=gen.uniform(0.08, 0.11),
            theta0_deg=gen.uniform(25, 45),
            theta_tip_deg=gen.uniform(100, 140),
            twist_deg=gen.uniform(0, 40),
            fold_deg=gen.uniform(5, 20),
        )
        parts.append(maize_blade(p, n_points=per, rng=gen, n_u=200, n_v=16).points)
    out = np.vstack(parts)
    out.flags.writeable = False  # shared between tests (cached)
    return out


def soil_square(seed: int, n: int, *, half: float = 0.8, sigma: float = 0.003) -> np.ndarray:
    """Soil z ~ N(0, sigma) on the square [-half, half]^2, metres."""
    gen = np.random.default_rng(seed)
    return np.c_[gen.uniform(-half, half, (n, 2)), gen.normal(0.0, sigma, n)]


_SCENES: dict[tuple[str, int], object] = {}


def scene(layout: str, seed: int):
    """Synthetic plot (metric, z up, untransformed), generated once per module."""
    key = (layout, seed)
    if key not in _SCENES:
        kw = {"n_plants": 1} if layout == "row" else {}
        _SCENES[key] = make_scene(layout=layout, seed=seed, density=0.1, transform=False, **kw)
    return _SCENES[key]


CUT_OUT = [("row", 0), ("row", 3), ("row", 8), ("exp2", 0)]  # all accepted as soil before the fix


# ---------------------------------------------------------------- synthetic plots
@pytest.mark.parametrize("layout,seed", CUT_OUT)
def test_plant_cut_out_of_its_soil_has_no_ground(layout, seed):
    s = scene(layout, seed)
    plant = s.cloud.input_points[s.labels["cls"] != 0]
    g = fit(plant, rng=seed)
    assert not g.found, g.reason
    assert not g.inliers.any()
    np.testing.assert_allclose(g.normal, Z, atol=1e-12)  # the documented fallback: +z ...
    # ... through a stem foot (the stems stand at z = 0, up to the soil's roughness: exp2's two
    # differ by 1.4 cm), not the lowest points: depth noise and mismatches reach 10 cm below
    feet = np.array([p["base_m"][2] for p in s.truth["plants"]])
    assert g.base.startswith("stem foot"), g.base
    assert np.abs(-g.offset - feet).min() < 0.012
    assert plant[:, 2].min() < feet.min() - 0.03


def test_every_stage_falls_back_to_one_base():
    """Without soil the ground, scale and skeleton stages put the base through the same stem foot.

    They had three rules (the 1st percentile of every point's height; the 0.1th of the plant
    points'; the 0.1th of the non-noise points'), then one percentile; now the stem foot
    (fallback_base), found once by the ground stage: strays below the foot, before or after the
    denoiser, do not move it, and the scale, traits and skeleton stages measure from it.
    """
    from laiflow.cloud import Cloud
    from laiflow.flow.data import FlowData
    from laiflow.stages.denoise import StatisticalOutlier
    from laiflow.stages.ground import RansacPlane
    from laiflow.stages.scale import PlantHeight
    from laiflow.testing.fixtures import make_run_context

    s = scene("row", 0)
    keep = s.labels["cls"] != 0  # the plant, its floaters and depth noise: no soil
    centre = s.cloud.input_points[keep].mean(axis=0)
    data = FlowData(cloud=Cloud(s.cloud.input_points[keep] - centre), up=Z)
    data = RansacPlane().run(data, make_run_context(0))
    assert not data.ground.found
    assert data.metric_plane()[1] == data.ground.offset  # one rule on one point set (scale 1 until the scale stage)
    before = data.ground.offset
    data = StatisticalOutlier().run(data, make_run_context(0))
    data = PlantHeight().run(data, make_run_context(0))
    assert data.ground.offset == before
    assert data.metric_plane()[1] == pytest.approx(data.ground.offset * data.scale_m_per_unit, abs=1e-12)
    foot = -centre[2]  # the synthetic stems stand at z = 0
    assert abs(-data.ground.offset - foot) < 0.01  # the strays below the foot lay 9 cm lower


@pytest.mark.parametrize("layout,seed", CUT_OUT)
def test_the_same_plant_on_its_soil_finds_the_soil(layout, seed):
    s = scene(layout, seed)
    pts, soil = s.cloud.input_points, s.labels["cls"] == 0
    assert soil.sum() > 0.3 * len(pts)
    g = fit(pts, rng=seed)
    assert g.found, g.reason
    truth = np.asarray(s.truth["ground_plane"]["normal"])
    assert angle_deg(g.normal, truth) < 0.5 and g.normal @ truth > 0
    assert g.inliers[soil].mean() > 0.8
    assert g.inliers[~soil].mean() < 0.05


@pytest.mark.parametrize("keep", [0.15, 0.05])
def test_plants_outnumbering_their_soil_still_find_it(keep):
    """Soil thinned to 15 % / 5 % of its points, so the plant (with its leaf plane) holds most."""
    s = scene("row", 3)
    pts, soil = s.cloud.input_points, s.labels["cls"] == 0
    gen = np.random.default_rng(1)
    sel = ~soil | (gen.random(len(pts)) < keep)
    pts, soil = pts[sel], soil[sel]
    assert soil.sum() < (~soil).sum()
    for hint in (None, Z):
        g = fit(pts, up_hint=hint, rng=2)
        assert g.found, (keep, hint, g.reason)
        assert angle_deg(g.normal, Z) < 1.0 and g.normal[2] > 0
        assert g.inliers[soil].mean() > 0.8


# ---------------------------------------------------------------- a lone sheet of leaves
@pytest.mark.parametrize("seed", [0, 1, 3, 4, 5])
def test_lone_vertical_leaf_sheet_is_not_soil(seed):
    pts = leaf_sheet(seed)
    rot = Rotation.from_rotvec(np.random.default_rng(seed).normal(size=3))  # any pose: no up is assumed
    for moved in (pts, rot.apply(pts) + np.array([4.0, -3.0, 2.0])):
        g = fit(moved, rng=seed)
        assert not g.found, g.reason
        assert not g.inliers.any()


@pytest.mark.parametrize("seed", [0, 1, 3])
@pytest.mark.parametrize("tilt", [0.0, 30.0])
def test_leaf_sheet_standing_on_soil_finds_the_soil(seed, tilt):
    """The same sheet on a soil square holding a quarter of the points, tilted up to 30 deg."""
    plant = leaf_sheet(seed)
    soil = soil_square(seed, len(plant) // 3)
    pts = np.vstack([soil, plant])
    rot = Rotation.from_rotvec(math.radians(tilt) * np.array([math.cos(seed), math.sin(seed), 0.0]))
    up = rot.apply(Z)
    g = fit(rot.apply(pts), rng=seed)
    assert g.found, g.reason
    assert angle_deg(g.normal, up) < 0.5 and g.normal @ up > 0
    assert g.inliers[: len(soil)].mean() > 0.95
    assert g.inliers[len(soil) :].mean() < 0.05


@settings(max_examples=5, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    log_scale=st.floats(-2.0, 3.0),  # from centimetre-sized units to millimetres
    seed=st.sampled_from([0, 1, 3]),
)
def test_sheet_verdicts_do_not_depend_on_pose_or_units(rotvec, log_scale, seed):
    """Rejected alone, found on soil: the same under any rotation and any length unit."""
    rot, k = Rotation.from_rotvec(rotvec), 10.0**log_scale
    plant = leaf_sheet(seed)
    soil = soil_square(seed, len(plant) // 3)
    assert not fit(k * rot.apply(plant), rng=seed).found
    g = fit(k * rot.apply(np.vstack([soil, plant])), rng=seed)
    assert g.found, g.reason
    up = rot.apply(Z)
    assert angle_deg(g.normal, up) < 0.5 and g.normal @ up > 0
    assert g.inliers[: len(soil)].mean() > 0.95


def test_min_alignment_is_the_test_that_rejects_the_leaf_plane():
    """Without the alignment test the former answer comes back: the leaf plane, vertical."""
    s = scene("row", 3)
    plant = s.cloud.input_points[s.labels["cls"] != 0]
    g = fit(plant, rng=3, min_alignment=0.0)
    assert g.found and abs(g.normal[2]) < 0.1  # a vertical plane
    assert not fit(plant, rng=3).found


# ---------------------------------------------------------------- the statistic itself
def _grid(n_side: int, step: float) -> np.ndarray:
    u = (np.arange(n_side) - n_side / 2) * step
    return np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)


@pytest.mark.parametrize("noise_spacings", [0.0, 0.5, 1.0, 2.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_alignment_of_a_noisy_plane_is_one(noise_spacings, seed):
    """A plane with normal noise up to 2 spacings: the local scale grows until normals are stable."""
    gen = np.random.default_rng(seed)
    step = 0.004
    uv = _grid(120, step) + gen.uniform(-step / 2, step / 2, (120 * 120, 2))
    pts = np.c_[uv, gen.normal(0.0, noise_spacings * step, len(uv))]
    rot = Rotation.from_rotvec(gen.normal(size=3))
    moved = rot.apply(pts)
    at = moved[gen.choice(len(moved), 1000, replace=False)]
    a = surface_alignment(moved, cKDTree(moved), at, rot.apply(Z))
    assert a > 0.97, a


@pytest.mark.parametrize("seed", [0, 1])
def test_alignment_across_parallel_sheets_is_zero(seed):
    """Horizontal sheets 5 cm apart, cut by the vertical plane x = 0: every local normal is
    perpendicular to the plane's normal."""
    gen = np.random.default_rng(seed)
    sheets = [np.c_[_grid(60, 0.005), np.full(3600, 0.05 * i)] for i in range(6)]
    pts = np.vstack(sheets) + np.c_[np.zeros((21600, 2)), gen.normal(0.0, 0.0005, 21600)]
    near = np.abs(pts[:, 0]) < 0.02
    tree = cKDTree(pts)
    a = surface_alignment(pts, tree, pts[near], np.array([1.0, 0.0, 0.0]))
    assert a < 0.05, a
    # and the horizontal plane through the lowest sheet aligns fully
    b = surface_alignment(pts, tree, pts[pts[:, 2] < 0.01], Z)
    assert b > 0.99, b


@pytest.mark.parametrize("copies", [2, 10])
def test_duplicated_points_do_not_hide_the_soil(copies):
    """Every point stored `copies` times (a merged export): patches of duplicates are degenerate,
    so the alignment is measured on the distinct points; the verdicts do not change."""
    plant = leaf_sheet(0)
    soil = soil_square(0, len(plant) // 3)
    g = fit(np.repeat(np.vstack([soil, plant]), copies, axis=0), rng=0)
    assert g.found, g.reason
    assert angle_deg(g.normal, Z) < 0.5 and g.normal[2] > 0
    assert float(re.search(r"alignment ([0-9.]+)", g.reason).group(1)) > 0.95  # 0.69 at 10 copies undeduplicated
    assert not fit(np.repeat(plant, copies, axis=0), rng=0).found
