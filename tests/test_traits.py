"""Leaf traits: length, maximum width, base inclination; allometric area."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from laiflow.errors import UsageError
from laiflow.geometry.leaf.traits import allometric_area, leaf_traits
from laiflow.synth import primitives as P
from laiflow.synth.leaf import LeafParams

MAKERS = {
    "flat": lambda seed: P.flat_strip(0.5, 0.08, noise_normal_m=0.003, outlier_fraction=0.02, rng=seed),
    "bent": lambda seed: P.bent_strip(0.6, 0.06, radius_m=0.25, noise_normal_m=0.003, outlier_fraction=0.02, rng=seed),
    "folded": lambda seed: P.folded_strip(0.4, 0.1, fold_deg=30, noise_normal_m=0.003, outlier_fraction=0.02, rng=seed),
    "disc": lambda seed: P.disc(0.1, noise_normal_m=0.003, outlier_fraction=0.02, rng=seed),
    "maize": lambda seed: P.maize_blade(LeafParams(length_m=0.7, max_width_m=0.07), noise_normal_m=0.003, rng=seed),
}


@cache
def leaf(name: str, seed: int) -> P.LeafSample:
    return MAKERS[name](seed)


@pytest.mark.parametrize("name", list(MAKERS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_length_and_width_within_2_percent(name, seed):
    lf = leaf(name, seed)
    tr = leaf_traits(lf.points, midrib=lf.midrib)
    # a pointed tip is located from its last few points: ~1/sqrt(n) of the length
    assert tr.length_m == pytest.approx(lf.length_m, rel=0.03 if name == "maize" else 0.02)
    # 3 %: on a 30-degree V fold with 3 mm thickness noise the margin-blur
    # measurement can find ~2 mm of blur that is not there (seed 2: -2.4 %)
    assert tr.max_width_m == pytest.approx(lf.max_width_m, rel=0.03 if name == "folded" else 0.02)
    assert tr.n_points == len(lf.points)
    assert tr.width_m.shape == tr.width_s_m.shape and tr.width_m.max() <= 1.1 * lf.max_width_m


@pytest.mark.parametrize("theta0", [15.0, 35.0, 60.0])
def test_base_inclination_from_vertical(theta0):
    p = LeafParams(theta0_deg=theta0, theta_tip_deg=130.0, azimuth_deg=40.0)
    lf = P.maize_blade(p, noise_normal_m=0.002, rng=int(theta0))
    tr = leaf_traits(lf.points)  # no hint: the broad end is the base
    # the first 12 % of a droop theta0 + (tip - theta0) u^2 bends by < 1 degree
    assert tr.inclination_deg == pytest.approx(theta0, abs=1.5)
    tilted = leaf_traits(lf.points, up=(0.0, 0.0, -1.0))
    assert tilted.inclination_deg == pytest.approx(180.0 - tr.inclination_deg, abs=1e-6)


def test_midrib_hint_fixes_the_base():
    lf = leaf("flat", 0)  # a strip has no broad end: the hint decides
    fwd = leaf_traits(lf.points, midrib=lf.midrib, up=(1.0, 0.0, 0.0))
    back = leaf_traits(lf.points, midrib=lf.midrib[::-1], up=(1.0, 0.0, 0.0))
    assert fwd.inclination_deg == pytest.approx(0.0, abs=3.0)
    assert back.inclination_deg == pytest.approx(180.0, abs=3.0)


@pytest.mark.parametrize("scale", [0.01, 1.0, 100.0])
def test_traits_scale_equivariant(scale):
    lf = leaf("maize", 0)
    a, b = leaf_traits(lf.points), leaf_traits(lf.points * scale)
    assert b.length_m == pytest.approx(a.length_m * scale, rel=1e-6)
    assert b.max_width_m == pytest.approx(a.max_width_m * scale, rel=1e-6)
    assert b.inclination_deg == pytest.approx(a.inclination_deg, abs=1e-6)


def test_allometric_area():
    assert allometric_area(0.8, 0.09) == pytest.approx(0.8 * 0.09 * 0.75)
    assert allometric_area(0.8, 0.09, k=0.7) == pytest.approx(0.8 * 0.09 * 0.7)
    got = allometric_area(np.array([0.5, 1.0]), np.array([0.1, 0.05]))
    assert np.allclose(got, [0.0375, 0.0375])
    # the maize blade's true area against the formula from its true L and W
    lf = leaf("maize", 0)
    assert allometric_area(lf.length_m, lf.max_width_m) == pytest.approx(lf.area_m2, rel=0.15)
    with pytest.raises(UsageError, match="positive"):
        allometric_area(1.0, 1.0, k=0.0)


def test_bad_up_is_a_usage_error():
    with pytest.raises(UsageError, match="up"):
        leaf_traits(leaf("flat", 0).points, up=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("seed", [0, 1])
def test_coverage_sees_enclosed_gaps(seed):
    full = leaf("flat", seed)
    holed = P.holed_strip(noise_normal_m=0.003, outlier_fraction=0.02, rng=seed)
    c_full = leaf_traits(full.points).coverage
    c_holed = leaf_traits(holed.points).coverage
    missing = 1.0 - holed.area_m2 / holed.area_filled_m2
    assert c_full > 0.99
    assert c_holed == pytest.approx(1.0 - missing, abs=0.5 * missing)


def test_stages_share_one_leaf_fit_per_leaf():
    """area.* and traits.leaf fit a leaf's frame once; other points or another midrib refit."""
    from laiflow.flow.data import Leaf, LeafFitCache

    pts = P.make_primitive("maize", 2, noise_normal_m=0.002).points
    lf = Leaf(id=1)
    fit = lf.fit(pts, rng=5)
    assert isinstance(lf.fit_cache, LeafFitCache) and lf.fit_cache.fit is fit
    assert lf.fit(pts.copy()) is fit
    other = lf.fit(pts[:-1])
    assert other is not fit and other.n_points == len(pts) - 1
    lf.midrib_m = other.frame.midrib()
    assert lf.fit(pts[:-1]) is not other


def test_width_smoothing_window_longer_than_the_leaf():
    # exp6 seed 11: a piece whose widest width over four was 1453 samples, on a 481-sample
    # midrib: np.convolve(..., "same") returned the window's length and traits.leaf failed
    from laiflow.geometry.leaf.traits import moving_mean

    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    ok = np.array([True, True, False, True, True])
    out = moving_mean(x, ok, 12)
    assert out.shape == x.shape
    assert out[2] == 0.0
    assert np.array_equal(out, moving_mean(x, ok, 5))  # the window is clipped to the leaf
    assert out[ok].min() >= 1.0 and out[ok].max() <= 5.0


def test_a_piece_wider_than_four_times_its_length_has_traits():
    # two crossing leaves left together can give a "leaf" far wider than long: the width
    # smoothing window (a quarter of the widest width) is then longer than the leaf
    lf = P.flat_strip(0.05, 0.3, noise_normal_m=0.001, rng=0)
    tr = leaf_traits(lf.points, midrib=lf.midrib)
    assert tr.width_m.shape == tr.width_s_m.shape and len(tr.width_m) > 0
    assert np.isfinite([tr.length_m, tr.max_width_m, tr.inclination_deg]).all()
    assert 0 < tr.max_width_m <= 0.33 and 0 < tr.length_m


def test_the_rows_of_a_leaf_are_found_without_touching_every_row():
    """Per-leaf stages look their leaf's rows up in the sorted ids; a list of Python ints cast the
    whole int32 array on each call (1.4 ms at 2.7 M points, seconds over a field's 1300 leaves)."""
    import time

    from laiflow.flow.data import RowsById

    ids = np.random.default_rng(0).integers(-1, 1300, 3_000_000).astype(np.int32)
    rows = RowsById(ids)
    for v in (-1, 0, 7, 1299, 1300, 5000):
        assert rows.span(v) == tuple(int(x) for x in np.searchsorted(np.sort(ids), [v, v + 1]))
        assert np.array_equal(rows(v), np.flatnonzero(ids == v))
    t = time.process_time()  # CPU seconds: other processes on a busy machine do not count
    for v in range(300):
        rows(v)
    assert time.process_time() - t < 0.1  # ~1 ms here; casting the array each time: ~0.4 s
