"""Analytic single-leaf primitives: exact truth, uniform sampling by area, artefacts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from laiflow.synth import primitives as P
from laiflow.synth.leaf import LeafParams, leaf_surface, leaf_truth


@pytest.mark.parametrize(
    "make, area",
    [
        (lambda: P.flat_strip(0.4, 0.06), 0.4 * 0.06),
        (lambda: P.disc(0.07), np.pi * 0.07**2),
        (lambda: P.bent_strip(0.5, 0.05, radius_m=0.2), 0.5 * 0.05),
        (lambda: P.folded_strip(0.3, 0.08, fold_deg=40.0), 0.3 * 0.08),
        (lambda: P.holed_strip(0.5, 0.1, n_holes=2, hole_radius_m=0.02), 0.05 - 2 * np.pi * 0.02**2),
    ],
)
def test_analytic_areas(make, area):
    leaf = make()
    assert leaf.area_m2 == pytest.approx(area, rel=1e-12)
    assert leaf.points.shape == (3000, 3)
    assert not leaf.is_outlier.any()


def test_maize_truth_is_its_own_triangulation():
    p = LeafParams(length_m=0.7, max_width_m=0.07)
    leaf = P.maize_blade(p, n_u=200, n_v=16)
    truth = leaf_truth(leaf_surface(p, n_u=200, n_v=16)[0])
    assert leaf.area_m2 == pytest.approx(truth["area_m2"], rel=1e-12)
    assert leaf.length_m == pytest.approx(0.7, rel=1e-3)
    assert leaf.max_width_m == pytest.approx(0.07, rel=2e-2)
    # a blade's area is below its bounding L x W and above the triangle L x W / 2
    assert 0.5 * 0.7 * 0.07 < leaf.area_m2 < 0.7 * 0.07


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bent_strip_uniform_in_arc_length_and_on_cylinder(seed):
    R, L = 0.15, 0.6  # bent by 4 rad, more than pi
    leaf = P.bent_strip(L, 0.05, radius_m=R, rng=seed)
    x, y, z = leaf.points.T
    assert np.allclose(np.hypot(x, z + R), R, atol=1e-12)
    theta = np.unwrap(np.arctan2(x, z + R))
    u = R * np.mod(theta, 2 * np.pi)
    assert stats.kstest(u / L, "uniform").pvalue > 1e-3
    assert stats.kstest(y / 0.05 + 0.5, "uniform").pvalue > 1e-3


def test_disc_uniform_by_area():
    leaf = P.disc(0.1, n_points=5000, rng=3)
    r2 = ((leaf.points[:, 0] - 0.1) ** 2 + leaf.points[:, 1] ** 2) / 0.01
    assert r2.max() <= 1.0
    assert stats.kstest(r2, "uniform").pvalue > 1e-3  # uniform by area <=> r^2 uniform


def test_folded_strip_geometry():
    leaf = P.folded_strip(0.3, 0.08, fold_deg=35.0, rng=1)
    y, z = leaf.points[:, 1], leaf.points[:, 2]
    e = np.radians(35.0)
    assert np.allclose(z, np.abs(y) * np.tan(e), atol=1e-12)
    v = np.abs(y) / np.cos(e)  # distance along the surface from the crease
    assert v.max() <= 0.04 + 1e-12 and v.max() > 0.0399
    assert stats.kstest(v / 0.04, "uniform").pvalue > 1e-3


def test_holes_are_empty_and_inside():
    leaf = P.holed_strip(0.5, 0.08, n_holes=3, rng=2)
    r = 0.2 * 0.08
    cu = 0.5 * (np.arange(3) + 0.5) / 3
    cv = 0.1 * 0.08 * np.array([1, -1, 1])
    d = np.hypot(leaf.points[:, :1] - cu, leaf.points[:, 1:2] - cv)
    assert d.min() > r
    assert leaf.area_filled_m2 == pytest.approx(0.04)
    with pytest.raises(ValueError, match="hole_radius_m"):
        P.holed_strip(0.5, 0.08, hole_radius_m=0.05)


def test_maize_sampling_uniform_by_area():
    leaf = P.maize_blade(n_points=6000, rng=4)
    # uniform by area <=> the share of points on the base half (by arc length) is its area share
    grid, s, _ = leaf_surface(LeafParams(), n_u=400, n_v=32)
    half = leaf_truth(grid[: np.searchsorted(s[:, 0], 0.3) + 1])["area_m2"]
    share = half / leaf.area_m2
    from scipy.spatial import cKDTree

    _, nn = cKDTree(grid.reshape(-1, 3)).query(leaf.points)
    base = s.reshape(-1)[nn] <= 0.3
    assert base.mean() == pytest.approx(share, abs=3 * np.sqrt(share * (1 - share) / 6000) + 2e-3)


def test_noise_normal_and_rays_and_outliers():
    clean = P.flat_strip(rng=5)
    noisy = P.flat_strip(noise_normal_m=0.002, rng=5)
    assert np.std(noisy.points[:, 2]) == pytest.approx(0.002, rel=0.06)
    key = lambda a: a[np.lexsort((a[:, 1], a[:, 0]))][:, :2]  # noqa: E731
    assert np.allclose(key(noisy.points), key(clean.points))  # normal noise only moves z
    vp = np.array([0.25, 0.0, 1.0])
    p = P.flat_strip(noise_along_rays_m=0.003, view_point=vp, rng=5).points
    foot = vp + (p - vp) * (vp[2] / (vp[2] - p[:, 2]))[:, None]  # back along the ray to z = 0
    assert np.all((foot[:, 0] > -1e-9) & (foot[:, 0] < 0.5 + 1e-9) & (np.abs(foot[:, 1]) < 0.04 + 1e-9))
    depth = np.linalg.norm(p - foot, axis=1) * np.sign(p[:, 2] - foot[:, 2]) * -1
    assert np.std(depth) == pytest.approx(0.003, rel=0.06) and abs(np.mean(depth)) < 3e-4
    out = P.maize_blade(n_points=2000, outlier_fraction=0.02, rng=6)
    assert out.points.shape == (2040, 3) and out.is_outlier.sum() == 40


def test_deterministic_for_a_seed():
    a = P.maize_blade(noise_normal_m=0.002, outlier_fraction=0.01, rng=11)
    b = P.maize_blade(noise_normal_m=0.002, outlier_fraction=0.01, rng=11)
    c = P.maize_blade(noise_normal_m=0.002, outlier_fraction=0.01, rng=12)
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.points, c.points)
