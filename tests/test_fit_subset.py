"""The leaf frame's surface fitted on an even subset of a dense working set (FIT_POINTS_PER_KNOT).

An approximation (issue 27's per-leaf time): the measured effect is in docs/method.md (Leaf area,
Frame fit subset); here the subset is even and pose-free, and on known blades the area stays within
a stated tolerance of fitting every point.
"""

from __future__ import annotations

import numpy as np
import pytest

from laiflow import registry
from laiflow.errors import UsageError
from laiflow.flow.data import Leaf
from laiflow.geometry.area.som import leaf_surface_area
from laiflow.geometry.leaf.fit import FIT_POINTS_PER_KNOT, fit_leaf
from laiflow.geometry.leaf.outline import fit_once
from laiflow.geometry.leaf.working_set import even_subset
from laiflow.synth import primitives as P
from laiflow.synth.leaf import LeafParams


def _rotation(gen: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(gen.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def test_even_subset_keeps_the_size_asked_for_in_increasing_rows():
    pts = np.random.default_rng(0).random((5000, 3))
    idx = even_subset(pts, 700, salt=3)
    assert len(idx) == 700 and np.all(np.diff(idx) > 0) and idx[0] >= 0 and idx[-1] < 5000
    np.testing.assert_array_equal(even_subset(pts, 5000), np.arange(5000))
    with pytest.raises(UsageError):
        even_subset(pts, 0)


def test_even_subset_is_even():
    # a thin slab like a blade: a random tenth leaves cells of a 10 x 10 grid with Poisson scatter
    # (variance about the mean, 10); the Z-order strata keep it far lower (measured 3.7)
    gen = np.random.default_rng(1)
    pts = gen.random((10000, 3)) * [1.0, 1.0, 0.01]
    cells = (np.floor(pts[:, :2] * 10) @ [10, 1]).astype(int)
    even = np.bincount(cells[even_subset(pts, 1000, salt=1)], minlength=100)
    rand = np.bincount(cells[gen.choice(10000, 1000, replace=False)], minlength=100)
    assert even.var() < 0.5 * even.mean() and rand.var() > 0.7 * rand.mean()


@pytest.mark.parametrize("seed", [0, 1])
def test_even_subset_ignores_the_pose_and_row_order(seed):
    gen = np.random.default_rng(seed)
    pts = gen.normal(size=(6000, 3)) * [0.3, 0.04, 0.01]
    pts[:, 2] += 0.5 * pts[:, 0] ** 2  # skewed, so the principal frame is fixed
    idx = even_subset(pts, 800, salt=seed)
    moved = pts @ _rotation(gen).T + gen.normal(size=3)
    assert len(np.setxor1d(even_subset(moved, 800, salt=seed), idx)) <= 4
    perm = gen.permutation(len(pts))
    assert len(np.setxor1d(perm[even_subset(pts[perm], 800, salt=seed)], idx)) <= 4


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_subset_fit_measures_a_known_blade_as_the_full_fit_does(seed):
    """Area on the subset within 2 % of fitting every point, per blade (measured, seeds 0-5: -0.1 to
    +1.3 % on 30 000-point maize blades, -0.1 to +0.5 % on a bent 3000-point strip), and both on the truth."""
    lf = P.maize_blade(
        LeafParams(length_m=0.7, max_width_m=0.08),
        n_points=30000,
        noise_normal_m=0.002,
        outlier_fraction=0.01,
        rng=seed,
    )
    gen = np.random.default_rng(seed)
    u = gen.random((3000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    strip = np.c_[u, 0.1 * u[:, 0] ** 2]
    for pts, true in ((lf.points, lf.area_m2), (strip, 0.04)):
        every = leaf_surface_area(pts, fit=fit_once(pts, rng=seed, per_knot=None)).area_m2
        sub = leaf_surface_area(pts, fit=fit_once(pts, rng=seed, per_knot=FIT_POINTS_PER_KNOT)).area_m2
        assert sub == pytest.approx(every, rel=0.02)
        assert sub == pytest.approx(true, rel=0.025)


def test_every_point_is_the_fit_on_the_whole_working_set():
    pts = P.maize_blade(n_points=2500, noise_normal_m=0.001, rng=0).points
    k = int(np.clip(len(pts) // 120, 8, 28))
    assert FIT_POINTS_PER_KNOT * k < len(pts)  # so the default fits a subset
    big = fit_leaf(pts, rng=0, per_knot=len(pts))  # a budget over the points: no subset
    every = fit_leaf(pts, rng=0, per_knot=None)
    np.testing.assert_array_equal(big[0].profile, every[0].profile)
    np.testing.assert_array_equal(big[1].t, every[1].t)
    sub = fit_leaf(pts, rng=0, per_knot=FIT_POINTS_PER_KNOT)
    np.testing.assert_array_equal(fit_leaf(pts, rng=0)[0].profile, every[0].profile)  # the default
    assert not np.array_equal(sub[0].profile, every[0].profile)
    # every point gets coordinates either way
    assert np.isfinite(sub[1].s).all() and sub[1].inlier.mean() > 0.95
    with pytest.raises(UsageError):
        fit_leaf(pts, per_knot=0)


def test_the_stage_switch_fits_the_subset():
    """Every point by default (the subset is redrawn by a micrometre rounding); the switch fits the subset."""
    pts = P.maize_blade(n_points=2500, noise_normal_m=0.001, rng=0).points
    leaf = Leaf(id=1)
    every = leaf.fit(pts, rng=0)
    assert leaf.fit(pts, rng=0, every_point=True) is every  # the default is every point, kept
    sub = leaf.fit(pts, rng=0, every_point=False)
    assert sub is not every and leaf.fit(pts, rng=0) is not every  # kept only for the last asked
    np.testing.assert_array_equal(every.frame.profile, fit_once(pts, rng=0, per_knot=None).frame.profile)
    np.testing.assert_array_equal(sub.frame.profile, fit_once(pts, rng=0, per_knot=FIT_POINTS_PER_KNOT).frame.profile)
    params = registry.get_stage("area.leaf_surface").Params
    assert params().fit_every_point is True and params(fit_every_point=False).fit_every_point is False
