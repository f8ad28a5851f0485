"""Scene geometry: point spacing, ground plane RANSAC, outliers, Euclidean clusters, scale."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from laiflow.geometry._core.spacing import point_spacing
from laiflow.geometry.filters.clusters import euclidean_clusters
from laiflow.geometry.filters.outliers import radius_outliers, statistical_outliers
from laiflow.geometry.ground.plane import fit_ground_plane
from laiflow.geometry.scale.height import heights_above_plane, reconstructed_plant_height, scale_from_height
from laiflow.testing.shapes import same_partition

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
        parts.append(
            curved_strip(
                gen,
                per if i < n_leaves - 1 else n - n_stem - per * (n_leaves - 1),
                base=base,
                azimuth=gen.uniform(0, 2 * np.pi),
                length=gen.uniform(0.3, 0.5),
                width=gen.uniform(0.05, 0.09),
                rise=gen.uniform(0.05, 0.15),
                droop=gen.uniform(0.2, 0.35),
            )
        )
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
    plants = np.vstack(
        [
            plant(gen, n_plant // 4 + (n_plant % 4 if i == 0 else 0), foot=f, height=gen.uniform(0.8, 1.0))
            for i, f in enumerate(feet)
        ]
    )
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
    moved = rot.apply(pts) + np.array([3.0, -7.0, 2.0])
    for hint in (None, rot.apply(Z)):
        fit = fit_ground_plane(moved, threshold=0.006, up_hint=hint, rng=seed)
        assert not fit.found, fit.reason
        assert "soil" in fit.reason
        assert not fit.inliers.any()
        assert np.linalg.norm(fit.normal) == pytest.approx(1.0)
        np.testing.assert_allclose(fit.normal, Z if hint is None else hint, atol=1e-12)  # fallback base
        if hint is None and tilt:
            continue  # +z assumed on a tilted plant: its stem leans 30 degrees, no column stands up
        # the base is through the stem foot (z = 0 before the motion), not the lowest point
        foot = rot.apply(np.zeros(3)) + np.array([3.0, -7.0, 2.0])
        assert fit.base.startswith("stem foot"), fit.base
        assert abs(float(heights_above_plane(foot[None], normal=fit.normal, offset=fit.offset)[0])) < 0.01


@settings(max_examples=5, deadline=None)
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


@pytest.mark.parametrize("seed", [12, 13])
def test_rough_soil_thicker_than_threshold(seed):
    pts, soil = field_scene(seed, noise=0.006)  # soil sigma equal to the threshold
    fit = fit_ground_plane(pts, threshold=0.006, rng=seed)
    assert fit.found, fit.reason
    assert angle_deg(fit.normal, Z) < 0.5 and fit.normal[2] > 0
    assert fit.inliers[soil].mean() == pytest.approx(0.68, abs=0.05)  # exactly the points within threshold


@pytest.mark.parametrize("seed", [14, 15])
def test_flat_leaf_patch_at_the_bottom_is_not_ground(seed):
    gen = np.random.default_rng(seed)
    pts = plant(gen, 12000, foot=(0.0, 0.0), height=0.9, n_leaves=6)
    lowest = pts[:, 2].min()
    patch = np.c_[gen.uniform(-0.25, 0.25, 4000), gen.uniform(0.0, 0.08, 4000), np.full(4000, lowest - 0.01)]
    fit = fit_ground_plane(np.vstack([pts, patch]), threshold=0.006, rng=seed)
    assert not fit.found, fit.reason
    assert not fit.inliers.any()


def test_ground_argument_errors():
    with pytest.raises(ValueError, match="threshold"):
        fit_ground_plane(np.zeros((10, 3)), threshold=0.0)
    with pytest.raises(ValueError, match="up_hint"):
        fit_ground_plane(np.random.default_rng(0).random((10, 3)), threshold=0.1, up_hint=[0, 0, 0])
    fit = fit_ground_plane(np.zeros((2, 3)), threshold=0.1, up_hint=Z)
    assert not fit.found and "3" in fit.reason


# --------------------------------------------------------------------------- outliers
def sphere_with_noise(seed, n_sphere=4000, n_noise=60):
    """Fibonacci points on a unit sphere plus noise at least 0.3 away from its surface."""
    gen = np.random.default_rng(seed)
    i = np.arange(n_sphere) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n_sphere), np.pi * (1 + 5**0.5) * i
    sphere = np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]
    sphere = Rotation.random(random_state=seed).apply(sphere) * gen.uniform(0.5, 2.0)
    scale = np.linalg.norm(sphere[0])
    noise = gen.uniform(-2, 2, (4 * n_noise, 3)) * scale
    r = np.linalg.norm(noise, axis=1) / scale
    noise = noise[np.abs(r - 1) > 0.3][:n_noise]
    pts = np.vstack([sphere, noise])
    truth = np.r_[np.zeros(len(sphere), bool), np.ones(len(noise), bool)]
    order = gen.permutation(len(pts))
    return pts[order], truth[order], scale


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_statistical_outliers_sphere(seed):
    pts, truth, _ = sphere_with_noise(seed)
    out = statistical_outliers(pts, k=16, std_ratio=2.0)
    assert out[truth].mean() > 0.9
    assert out[~truth].mean() < 0.005
    before = pts.copy()
    statistical_outliers(pts)
    np.testing.assert_array_equal(pts, before)


def test_statistical_outliers_match_open3d():
    o3d = pytest.importorskip("open3d")
    pts, _, _ = sphere_with_noise(3)
    for k, ratio in [(8, 1.0), (16, 2.0), (30, 3.0)]:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        _, kept = pcd.remove_statistical_outlier(nb_neighbors=k, std_ratio=ratio)
        theirs = np.ones(len(pts), bool)
        theirs[np.asarray(kept)] = False
        # Open3D's k includes the point itself: the same test with one neighbour less
        np.testing.assert_array_equal(statistical_outliers(pts, k=k - 1, std_ratio=ratio), theirs)


@pytest.mark.parametrize("seed", [0, 4])
def test_radius_outliers_sphere_and_brute_force(seed):
    pts, truth, _scale = sphere_with_noise(seed, n_sphere=1500, n_noise=40)
    radius = 3 * point_spacing(pts)  # noise is >= 0.3 away, sphere spacing ~0.09 (times scale)
    out = radius_outliers(pts, radius=radius, min_neighbors=5)
    assert out[truth].mean() > 0.95 and not out[~truth].any()
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    counts = (d <= radius).sum(1) - 1
    for m in (1, 5, 12):
        np.testing.assert_array_equal(radius_outliers(pts, radius=radius, min_neighbors=m), counts < m)


def test_outliers_small_inputs():
    assert statistical_outliers(np.zeros((2, 3))).tolist() == [False, False]
    assert radius_outliers(np.zeros((0, 3)), radius=1.0, min_neighbors=1).shape == (0,)
    with pytest.raises(ValueError, match="radius"):
        radius_outliers(np.zeros((3, 3)), radius=0.0, min_neighbors=1)


# --------------------------------------------------------------------------- clusters
def brute_force_partition(pts, tol):
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    return connected_components(csr_matrix(d <= tol), directed=False)[1]


def test_clusters_of_separated_blobs():
    gen = np.random.default_rng(0)
    sizes = [50, 400, 5, 120, 250]
    centres = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float) * 10
    pts = np.vstack([c + gen.normal(0, 0.3, (s, 3)) for c, s in zip(centres, sizes)])
    truth = np.repeat(np.arange(len(sizes)), sizes)
    order = gen.permutation(len(pts))
    pts, truth = pts[order], truth[order]
    labels = euclidean_clusters(pts, tolerance=2.0)
    assert labels.dtype == np.int32
    rank = np.argsort(np.argsort(-np.array(sizes)))  # blob -> expected label (size descending)
    np.testing.assert_array_equal(labels, rank[truth])
    kept = euclidean_clusters(pts, tolerance=2.0, min_size=50)
    np.testing.assert_array_equal(kept, np.where(np.array(sizes)[truth] >= 50, rank[truth], -1))
    assert set(euclidean_clusters(pts, tolerance=2.0, min_size=1000).tolist()) == {-1}


def test_chains_join_at_the_tolerance_and_not_beyond():
    step = np.arange(30, dtype=float)
    near = np.c_[step, np.zeros(30), np.zeros(30)]  # steps of exactly 1.0
    far = np.c_[step * 1.001, np.full(30, 5.0), np.zeros(30)]  # steps just above 1.0
    labels = euclidean_clusters(np.vstack([near, far]), tolerance=1.0)
    assert len(set(labels[:30].tolist())) == 1 and labels[0] == 0
    assert len(set(labels[30:].tolist())) == 30
    # a helix chain whose ends are far apart is still one cluster
    t = np.linspace(0, 20 * np.pi, 2000)
    helix = np.c_[np.cos(t), np.sin(t), 0.05 * t]
    assert set(euclidean_clusters(helix, tolerance=0.05).tolist()) == {0}


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_clusters_match_brute_force_across_slabs(seed, monkeypatch):
    import laiflow.geometry.filters.clusters as cluster

    gen = np.random.default_rng(seed)
    pts = gen.uniform(0, 1, (700, 3)) * [1, 1, 0.2]
    tol = gen.uniform(0.04, 0.08)
    truth = brute_force_partition(pts, tol)
    for slab in (1 << 18, 64, 7):
        monkeypatch.setattr(cluster, "SLAB_POINTS", slab)
        labels = euclidean_clusters(pts, tolerance=tol)
        assert same_partition(labels, truth)
        sizes = np.bincount(labels)
        assert np.all(np.diff(sizes) <= 0)


def test_clusters_empty_and_errors():
    assert euclidean_clusters(np.zeros((0, 3)), tolerance=1.0).shape == (0,)
    np.testing.assert_array_equal(euclidean_clusters(np.zeros((4, 3)), tolerance=1e-9), [0, 0, 0, 0])
    with pytest.raises(ValueError, match="tolerance"):
        euclidean_clusters(np.zeros((4, 3)), tolerance=-1.0)


# --------------------------------------------------------------------------- scale
def test_heights_above_plane_signed_and_normalised():
    pts = np.array([[0, 0, 3.0], [1, 2, -1.0], [5, 5, 0.5]])
    np.testing.assert_allclose(heights_above_plane(pts, normal=[0, 0, 2.0], offset=-1.0), [2.5, -1.5, 0.0])
    n = Rotation.from_rotvec([0.4, 0.1, 0]).apply(Z)
    h = heights_above_plane(pts, normal=n, offset=0.3)
    np.testing.assert_allclose(h, pts @ n + 0.3)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("unit", [1.0, 37.0])
def test_plant_height_ignores_floaters(seed, unit):
    gen = np.random.default_rng(seed)
    pts, _ = field_scene(seed, n=12000, outlier_frac=0.0)
    top = pts[:, 2].max()
    floaters = np.c_[gen.uniform(-0.5, 0.5, (5, 2)), gen.uniform(top + 0.1, top + 0.5, 5)]
    rot = Rotation.random(random_state=seed)
    moved = rot.apply(np.vstack([pts, floaters])) * unit
    n = rot.apply(Z)
    h = reconstructed_plant_height(moved, normal=n, offset=0.0)
    assert h == pytest.approx(top * unit, rel=1e-9)  # the highest supported point itself
    assert reconstructed_plant_height(moved, normal=n, offset=0.0, min_neighbors=0) > (top + 0.09) * unit
    q = reconstructed_plant_height(moved, normal=n, offset=0.0, quantile=0.5)
    assert q == pytest.approx(np.median(pts[:, 2][reconstructed_support(pts)]) * unit, rel=0.05)


def reconstructed_support(pts):
    return ~radius_outliers(pts, radius=4 * point_spacing(pts), min_neighbors=4)


@pytest.mark.parametrize(
    ("real", "recon", "expected"), [(2.0, 4.0, 0.5), (1.75, 1.75, 1.0), (0.3, 0.001, 300.0), (2, 1, 2.0)]
)
def test_scale_from_height(real, recon, expected):
    assert scale_from_height(real, recon) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(("real", "recon"), [(0.0, 1.0), (1.0, 0.0), (-1.0, 2.0), (1.0, math.nan), (math.inf, 1.0)])
def test_scale_from_height_rejects_bad_heights(real, recon):
    with pytest.raises(ValueError, match="height > 0"):
        scale_from_height(real, recon)
