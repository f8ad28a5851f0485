"""Scene geometry: point spacing, ground plane RANSAC, outliers, Euclidean clusters, scale."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from laiflow.geometry.cluster import euclidean_clusters
from laiflow.geometry.ground import fit_ground_plane, guess_up
from laiflow.geometry.outliers import radius_outliers, statistical_outliers
from laiflow.geometry.scale import heights_above_plane, reconstructed_plant_height, scale_from_height
from laiflow.geometry.spacing import point_spacing

Z = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- scenes
def curved_strip(gen, n, *, base, azimuth, length, width, rise, droop):
    """Points on a leaf-like strip leaving `base` towards `azimuth`: rises, then droops."""
    s = gen.random(n)
    t = gen.uniform(-1, 1, n)
    radial = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    side = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    w = width * np.sqrt(np.sin(np.pi * np.clip(s, 0.02, 0.98)))
    r = length * s
    z = rise * s - droop * s**2
    return base + np.outer(r, radial) + np.outer(z, Z) + np.outer(t * w / 2, side)


def plant(gen, n, *, foot, height, n_leaves=6, height_base=0.0):
    """A plant: a vertical stem of radius 1 cm and curved strips up it. Returns (n, 3)."""
    n_stem = n // 5
    h = gen.uniform(0, height, n_stem)
    a = gen.uniform(0, 2 * np.pi, n_stem)
    stem = np.c_[foot[0] + 0.01 * np.cos(a), foot[1] + 0.01 * np.sin(a), height_base + h]
    parts = [stem]
    per = (n - n_stem) // n_leaves
    for i in range(n_leaves):
        base = np.array([foot[0], foot[1], height_base + height * (0.25 + 0.65 * i / max(n_leaves - 1, 1))])
        parts.append(curved_strip(
            gen, per if i < n_leaves - 1 else n - n_stem - per * (n_leaves - 1),
            base=base, azimuth=gen.uniform(0, 2 * np.pi), length=gen.uniform(0.3, 0.5),
            width=gen.uniform(0.05, 0.09), rise=gen.uniform(0.05, 0.15), droop=gen.uniform(0.2, 0.35),
        ))
    return np.vstack(parts)


def field_scene(seed, n=20000, soil_frac=0.1, outlier_frac=0.2, noise=0.002):
    """Soil square z=0 (side 1.2 m), plants over it (70 %), uniform outliers in the box.

    Returns points and the boolean mask of soil points.
    """
    gen = np.random.default_rng(seed)
    n_soil = int(n * soil_frac)
    n_out = int(n * outlier_frac)
    n_plant = n - n_soil - n_out
    soil = np.c_[gen.uniform(-0.6, 0.6, (n_soil, 2)), gen.normal(0, noise, n_soil)]
    feet = [(-0.3, -0.3), (0.3, -0.3), (-0.3, 0.3), (0.3, 0.3)]
    plants = np.vstack([
        plant(gen, n_plant // 4 + (n_plant % 4 if i == 0 else 0), foot=f, height=gen.uniform(0.8, 1.0))
        for i, f in enumerate(feet)
    ])
    outliers = np.c_[gen.uniform(-0.7, 0.7, (n_out, 2)), gen.uniform(-0.1, 1.1, n_out)]
    pts = np.vstack([soil, plants, outliers])
    truth = np.zeros(len(pts), dtype=bool)
    truth[:n_soil] = True
    return pts, truth


def angle_deg(a, b):
    return math.degrees(math.acos(np.clip(abs(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


# --------------------------------------------------------------------------- spacing
@pytest.mark.parametrize("step", [0.001, 0.01, 2.5])
@pytest.mark.parametrize("dup", [False, True])
def test_point_spacing_grid(step, dup):
    g = np.stack(np.meshgrid(np.arange(40), np.arange(30), [0.0], indexing="ij"), -1).reshape(-1, 3) * step
    pts = np.vstack([g, g, g]) if dup else g
    assert point_spacing(pts) == pytest.approx(step, rel=1e-9)
    # 2nd distinct neighbour on a square grid is also at one step (4 of them); 5th is at sqrt(2)
    assert point_spacing(pts, k=5) == pytest.approx(step * math.sqrt(2), rel=1e-9)


def test_point_spacing_sample_and_errors():
    gen = np.random.default_rng(3)
    pts = gen.random((50000, 3))
    a = point_spacing(pts, sample=5000, rng=1)
    b = point_spacing(pts, sample=50000)
    assert a == pytest.approx(b, rel=0.03)
    # Poisson process in a cube: mean NN distance ~ 0.554 * rho^(-1/3); median a bit lower
    assert 0.4 * 50000 ** (-1 / 3) < b < 0.6 * 50000 ** (-1 / 3)
    with pytest.raises(ValueError, match="distinct"):
        point_spacing(np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        point_spacing(np.zeros((10, 2)))


# --------------------------------------------------------------------------- ground
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ground_plants_outnumber_soil(seed):
    pts, soil = field_scene(seed)
    fit = fit_ground_plane(pts, threshold=0.006, rng=seed)
    assert fit.found, fit.reason
    assert angle_deg(fit.normal, Z) < 0.5
    assert fit.normal[2] > 0  # towards the plants
    assert abs(fit.offset) < 0.002
    assert fit.inliers[soil].mean() > 0.97
    # inliers that are not soil: outliers and stem bases inside the slab only
    assert (fit.inliers & ~soil).sum() < 0.1 * soil.sum()


@pytest.mark.parametrize("seed", [3, 4])
def test_ground_tilted_30_degrees(seed):
    pts, soil = field_scene(seed)
    rot = Rotation.from_rotvec(math.radians(30) * np.array([math.cos(seed), math.sin(seed), 0.0]))
    moved = rot.apply(pts) + np.array([5.0, -2.0, 1.0])
    up_true = rot.apply(Z)
    for hint in (None, Z, up_true):
        fit = fit_ground_plane(moved, threshold=0.006, up_hint=hint, rng=seed)
        assert fit.found, (hint, fit.reason)
        assert angle_deg(fit.normal, up_true) < 0.5
        assert fit.normal @ up_true > 0
        assert fit.inliers[soil].mean() > 0.97
    # the soil is 30 deg off the hint: a 20 deg limit must reject it
    fit = fit_ground_plane(moved, threshold=0.006, up_hint=Z, max_tilt_deg=20.0, rng=seed)
    assert not fit.found
    assert not fit.inliers.any()


def test_ground_normal_points_to_plants_when_upside_down():
    pts, soil = field_scene(5)
    flipped = pts * np.array([1.0, -1.0, -1.0])  # rotation by 180 deg about x
    fit = fit_ground_plane(flipped, threshold=0.006, rng=5)
    assert fit.found, fit.reason
    assert angle_deg(fit.normal, Z) < 0.5 and fit.normal[2] < 0
    h = heights_above_plane(flipped[~soil], normal=fit.normal, offset=fit.offset)
    assert np.median(h) > 0.2


@pytest.mark.parametrize("seed", [6, 7, 8])
@pytest.mark.parametrize("tilt", [0.0, 30.0])
def test_no_ground_single_plant(seed, tilt):
    gen = np.random.default_rng(seed)
    pts = plant(gen, 15000, foot=(0.0, 0.0), height=1.0, n_leaves=7)
    rot = Rotation.from_rotvec(math.radians(tilt) * np.array([0.0, 1.0, 0.0]))
    moved = rot.apply(pts)
    for hint in (None, rot.apply(Z)):
        fit = fit_ground_plane(moved, threshold=0.006, up_hint=hint, rng=seed)
        assert not fit.found, fit.reason
        assert "soil" in fit.reason
        assert not fit.inliers.any()
        assert np.linalg.norm(fit.normal) == pytest.approx(1.0)
        if hint is not None:
            np.testing.assert_allclose(fit.normal, hint, atol=1e-12)
        h = heights_above_plane(moved, normal=fit.normal, offset=fit.offset)
        assert np.mean(h >= 0) == pytest.approx(0.99, abs=0.002)


def test_guess_up_finds_stem_axis():
    gen = np.random.default_rng(9)
    pts = plant(gen, 20000, foot=(0.0, 0.0), height=1.6, n_leaves=8)
    for rotvec in ([0, 0, 0], [0.5, 0, 0], [0, -1.2, 0.3], [0, 2.5, 0.3]):
        rot = Rotation.from_rotvec(rotvec)
        up = guess_up(rot.apply(pts))
        stem = rot.apply(Z)
        assert angle_deg(up, stem) < 10  # the stem axis, either sign
        assert up[2] > 0  # sign: the input's +z


@settings(max_examples=8, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    shift=st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3),
)
def test_ground_rigid_motion_invariance(rotvec, shift):
    pts, _ = field_scene(11, n=8000)
    base = fit_ground_plane(pts, threshold=0.006, rng=0)
    rot = Rotation.from_rotvec(rotvec)
    moved = fit_ground_plane(rot.apply(pts) + shift, threshold=0.006, rng=0)
    assert base.found and moved.found
    assert abs(int(moved.inliers.sum()) - int(base.inliers.sum())) <= 0.01 * base.inliers.sum()
    assert angle_deg(moved.normal, rot.apply(base.normal)) < 0.2
    assert moved.normal @ rot.apply(base.normal) > 0


def test_ground_argument_errors():
    with pytest.raises(ValueError, match="threshold"):
        fit_ground_plane(np.zeros((10, 3)), threshold=0.0)
    with pytest.raises(ValueError, match="up_hint"):
        fit_ground_plane(np.random.default_rng(0).random((10, 3)), threshold=0.1, up_hint=[0, 0, 0])
    fit = fit_ground_plane(np.zeros((2, 3)), threshold=0.1, up_hint=Z)
    assert not fit.found and "3" in fit.reason
