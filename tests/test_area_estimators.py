"""Leaf frame (s, t, h), outline estimators and the flattened-Delaunay area."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from laiflow.errors import InputError, UsageError
from laiflow.geometry.leaf.fit import fit_leaf, leaf_frame
from laiflow.geometry.leaf.margins import band_edges, robust_end
from laiflow.geometry.leaf.outline import flattened_area, leaf_outline, outline_edges
from laiflow.synth import primitives as P
from laiflow.synth.leaf import LeafParams

NOISE = 0.003
FLOATERS = 0.02

NAMES = list(P.SUITE) + ["maize_rays"]


@cache
def leaf(name: str, seed: int) -> P.LeafSample:
    if name == "maize_rays":  # MVS-like depth noise along viewing rays, a wider twisted blade
        return P.make_primitive(
            "maize",
            seed,
            noise_normal_m=0.0,
            noise_along_rays_m=NOISE,
            params=LeafParams(length_m=0.8, max_width_m=0.08, twist_deg=60),
        )
    return P.make_primitive(name, seed, noise_normal_m=NOISE, outlier_fraction=FLOATERS)


# --- leaf frame ---------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_frame_coordinates_on_a_bent_strip(seed):
    R, L, W = 0.2, 0.5, 0.08
    lf = P.bent_strip(L, W, radius_m=R, noise_normal_m=0.002, rng=seed)
    fr, lc = fit_leaf(lf.points)
    x, y, z = lf.points.T
    u = R * np.arctan2(x, z + R)  # true arc length along the strip
    s = lc.s if np.corrcoef(lc.s, u)[0, 1] > 0 else fr.base_s + fr.tip_s - lc.s
    slope, icpt = np.polyfit(u, s, 1)
    assert slope == pytest.approx(1.0, abs=5e-3)  # arc length, not chord or projection
    assert np.std(s - (slope * u + icpt)) < 1e-3
    k, c0 = np.polyfit(np.abs(y), np.abs(lc.t), 1)  # across, along the surface
    assert k == pytest.approx(1.0, abs=0.01) and np.std(np.abs(lc.t) - k * np.abs(y) - c0) < 1.5e-3
    h_true = R - np.hypot(x, z + R)
    assert np.corrcoef(np.abs(lc.h), np.abs(h_true))[0, 1] > 0.95
    assert fr.sigma_h_m == pytest.approx(0.002, rel=0.15)
    assert fr.length_m == pytest.approx(L, rel=5e-3)


def test_frame_t_is_measured_along_a_v_fold():
    lf = P.folded_strip(0.4, 0.1, fold_deg=35, noise_normal_m=0.002, rng=3)
    _, lc = fit_leaf(lf.points)
    v = np.abs(lf.points[:, 1]) / np.cos(np.radians(35))
    # measured 0.98-0.99: the crease is slightly rounded by the fit (not cos(35) = 0.82)
    assert np.polyfit(v, np.abs(lc.t), 1)[0] == pytest.approx(1.0, abs=0.025)


def test_frame_to_world_round_trip_and_midrib_hint():
    lf = leaf("maize", 0)
    fr, lc = fit_leaf(lf.points, midrib=lf.midrib)
    on = fr.to_world(lc.s, lc.t)
    again = fr.coords(on)
    ok = lc.inlier
    assert np.allclose(again.s[ok], lc.s[ok], atol=1e-4) and np.allclose(again.t[ok], lc.t[ok], atol=1e-4)
    assert np.abs(again.h[ok]).max() < 1e-4
    # the hint fixes the base: the frame's base is the blade's collar
    assert np.linalg.norm(fr.midrib()[0] - lf.midrib[0]) < 0.01
    assert fr.length_m == pytest.approx(lf.length_m, rel=0.03)  # a pointed tip is known to ~1/sqrt(n)


def test_frame_errors():
    with pytest.raises(InputError, match="at least 12"):
        leaf_frame(np.zeros((5, 3)))
    with pytest.raises(InputError, match="NaN"):
        leaf_frame(np.full((20, 3), np.nan))


def test_robust_end_blunt_with_floaters():
    for seed in range(5):
        x = np.random.default_rng(seed).random(3000)
        x = np.concatenate([x, [1.02, 1.05]])  # two floaters past the end
        assert robust_end(x) == pytest.approx(1.0, abs=0.008)
        assert robust_end(x, side=-1) == pytest.approx(0.0, abs=0.008)


def test_robust_end_pointed_beats_the_sample_maximum():
    # density 2 (1 - x): a tip tapering linearly; its last point sits ~1/sqrt(n) short
    ends, maxima = [], []
    for seed in range(12):
        x = 1.0 - np.sqrt(1.0 - np.random.default_rng(seed).random(3000))
        ends.append(robust_end(x))
        maxima.append(x.max())
    assert abs(np.mean(ends) - 1.0) < 0.5 * abs(np.mean(maxima) - 1.0)
    assert np.max(np.abs(np.array(ends) - 1.0)) < 0.045


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_band_edges_unbiased_and_blind_to_central_holes(seed):
    gen = np.random.default_rng(seed)
    s = gen.uniform(0, 1, 40000)
    t = gen.uniform(-0.3, 0.5, 40000)
    hole = np.abs(t - 0.1) < 0.15  # a gap in the middle of every band
    left, right, cnt = band_edges(s[~hole], t[~hole], np.linspace(0, 1, 11))
    assert np.allclose(left.mean(), -0.3, atol=4e-3) and np.allclose(right.mean(), 0.5, atol=4e-3)
    # the plain quantile span would be pushed out by the gap: 2 IQR = 1.1 here, not 0.8
    assert cnt.sum() == (~hole).sum()


# --- outline and flattened area --------------------------------------------------


@pytest.mark.parametrize("shape", ["rect", "disc"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_half_cell_correction_on_uniform_samples(shape, seed):
    gen = np.random.default_rng(seed)
    if shape == "rect":
        st2 = gen.uniform([0, -0.04], [0.5, 0.04], (3000, 2))
        true = 0.04
    else:
        r, th = 0.1 * np.sqrt(gen.random(3000)), gen.uniform(0, 2 * np.pi, 3000)
        st2 = np.column_stack([r * np.cos(th), r * np.sin(th)])
        true = np.pi * 0.01
    from laiflow.geometry._core.spacing import point_spacing

    sp = point_spacing(np.column_stack([st2, np.zeros(len(st2))]))
    ol = leaf_outline(st2[:, 0], st2[:, 1], spacing=sp)
    assert ol.triangle_area_m2 < 0.98 * true  # the uncorrected triangle sum misses the rim
    assert ol.area_m2 == pytest.approx(true, rel=0.012)
    left, right = outline_edges(ol, np.array([0.0 if shape == "disc" else 0.25]))
    assert right[0] - left[0] == pytest.approx(0.2 if shape == "disc" else 0.08, rel=0.03)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_flattened_within_3_percent(name, seed):
    lf = leaf(name, seed)
    res = flattened_area(lf.points)
    assert res.area_m2 == pytest.approx(lf.area_filled_m2, rel=0.03)
    assert res.diagnostics["n_used"] <= len(lf.points)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_flattened_keeps_real_holes(seed):
    lf = leaf("holes", seed)
    res = flattened_area(lf.points, holes="keep")
    assert res.area_m2 == pytest.approx(lf.area_m2, rel=0.03)
    filled = flattened_area(lf.points)
    assert filled.area_m2 - res.area_m2 == pytest.approx(lf.area_filled_m2 - lf.area_m2, rel=0.15)


def test_flattening_is_not_area_preserving_on_a_twisted_leaf():
    # 3-D triangle areas are used because the unrolled plane loses the stretch of twist: a
    # blade's margins travel farther than its midrib (measured: half a turn adds < 0.01 %, a
    # whole turn 2.3 %, which the unrolled plane misses)
    lf = P.maize_blade(LeafParams(twist_deg=360, theta_tip_deg=150, max_width_m=0.1))
    res = flattened_area(lf.points)
    assert res.area_m2 == pytest.approx(lf.area_m2, rel=0.03)
    assert res.area_m2 > 1.01 * res.area_2d_m2
    assert abs(res.area_m2 / lf.area_m2 - 1) < abs(res.area_2d_m2 / lf.area_m2 - 1)


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 10**6), shift=st.floats(-100.0, 100.0))
def test_flattened_rotation_translation_invariant(seed, shift):
    lf = leaf("bent", 2)
    rot = Rotation.random(random_state=seed).as_matrix()
    moved = lf.points @ rot.T + shift
    assert flattened_area(moved).area_m2 == pytest.approx(flattened_area(lf.points).area_m2, rel=5e-3)


def test_flattened_scale_equivariant_and_errors():
    pts = leaf("maize", 1).points
    base = flattened_area(pts).area_m2
    assert flattened_area(pts * 100.0).area_m2 == pytest.approx(base * 1e4, rel=1e-6)
    with pytest.raises(UsageError, match="holes"):
        flattened_area(pts, holes="sometimes")


def _blurred_strip(seed, width, n, blur):
    """A 0.3 m strip ``width`` wide, uniformly sampled, its points blurred across by ``blur`` (s, t)."""
    gen = np.random.default_rng(seed)
    st2 = gen.uniform([0, -width / 2], [0.3, width / 2], (n, 2))
    st2[:, 1] += gen.normal(0.0, blur, n)
    return st2


def _outline(st2, spacing=None):
    from laiflow.geometry._core.spacing import point_spacing

    sp = point_spacing(np.column_stack([st2, np.zeros(len(st2))])) if spacing is None else spacing
    return leaf_outline(st2[:, 0], st2[:, 1], spacing=sp)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("width", "n", "blur"), [(0.05, 4000, 0.002), (0.012, 1200, 0.002), (0.05, 4000, 0.0)])
def test_outline_unbiased_under_margin_blur(seed, width, n, blur):
    # MVS depth noise along oblique rays blurs points across the margin: the alpha
    # outline follows the blurred points; the measured blur offset brings it back
    # (wide strips: plateau inside each margin; narrow ones: plateau in the middle)
    ol = _outline(_blurred_strip(seed, width, n, blur))
    true = 0.3 * width
    # narrow blades (half-width 6 spacings, 3 blurs) use the middle plateau, which
    # the blur still dents: measured +4 to +8 % (uncorrected: about +30 %); wide blurred
    # ones scatter by the blur's sampling (seeds 0-39: mean |error| 1.6 %, largest 4.4 %)
    assert ol.area_m2 == pytest.approx(true, rel=0.09 if width < 0.02 else (0.03 if blur else 0.02))
    if width > 0.02:
        left, right = outline_edges(ol, np.linspace(0.05, 0.25, 41))
        assert np.mean(right - left) == pytest.approx(width, rel=0.03)
    if blur:
        assert ol.blur.offset_m < -0.25 * blur  # the uncorrected outline is outside the margin


def test_outline_blur_correction_has_no_bias_over_seeds():
    # the scatter of one strip is the blur's sampling; over seeds it averages out (seeds 0-39: -0.5 %)
    width, n, blur = 0.05, 4000, 0.002
    err = [_outline(_blurred_strip(seed, width, n, blur)).area_m2 / (0.3 * width) - 1 for seed in range(12)]
    assert abs(np.mean(err)) < 0.01


def test_outline_area_does_not_jump_with_the_blur():
    # A 25 mm strip blurred by 1.35-1.8 mm: the margin plateau is three windows wide in a few
    # bands only. Taken whole on 4 band sides, or dropped at 3 sigma = w, the area jumped between
    # -20 % and +10 % from one blur to the next (steps of 20 %); it is handed over to the middle's
    # plateau gradually.
    from laiflow.geometry._core.spacing import point_spacing

    width, n = 0.025, 2500
    gen = np.random.default_rng(0)
    base = gen.uniform([0, -width / 2], [0.3, width / 2], (n, 2))
    z = gen.normal(0.0, 1.0, n)
    sp = point_spacing(np.column_stack([base, np.zeros(n)]))
    err = [
        _outline(base + np.c_[np.zeros(n), blur * z], spacing=sp).area_m2 / (0.3 * width) - 1
        for blur in np.linspace(0.0010, 0.0020, 21)
    ]
    # (steps of a few per cent remain where the set of wide-enough bands changes)
    assert max(np.abs(err)) < 0.05
    assert max(np.abs(np.diff(err))) < 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_duplicated_points_are_one_location(seed):
    """Every point twice (merged scans): same spacing and inliers, same areas (was spacing 0, every leaf failed)."""
    from laiflow.geometry.area.som import leaf_surface_area

    pts = leaf("maize", seed).points
    twice = np.repeat(pts, 2, axis=0)
    fr1, lc1 = fit_leaf(pts)
    fr2, lc2 = fit_leaf(twice)
    assert fr2.spacing_m == pytest.approx(fr1.spacing_m, rel=0.02) and fr2.spacing_m > 0
    assert abs(lc2.inlier.mean() - lc1.inlier.mean()) < 0.01
    np.testing.assert_array_equal(lc2.inlier[::2], lc2.inlier[1::2])  # copies agree
    a1, a2 = flattened_area(pts).area_m2, flattened_area(twice).area_m2
    assert a2 == pytest.approx(a1, rel=0.02)
    assert leaf_surface_area(twice).area_m2 == pytest.approx(leaf_surface_area(pts).area_m2, rel=0.02)


@pytest.mark.parametrize("seed", [0, 3])
def test_shared_fit_gives_the_answers_of_a_fresh_fit(seed):
    """One fit_once per leaf, passed to every estimator, changes no answer; a fit of other points is refused."""
    from laiflow.geometry.area.som import leaf_surface_area
    from laiflow.geometry.leaf.outline import fit_once
    from laiflow.geometry.leaf.traits import leaf_traits

    pts = leaf("maize_rays", seed).points
    fit = fit_once(pts, rng=seed)
    for _ in range(2):  # the second round reuses the kept outlines
        assert leaf_surface_area(pts, fit=fit, rng=99).area_m2 == leaf_surface_area(pts, rng=seed).area_m2
        assert (
            leaf_surface_area(pts, fit=fit, holes="keep").area_m2
            == leaf_surface_area(pts, holes="keep", rng=seed).area_m2
        )
        assert flattened_area(pts, fit=fit).area_m2 == flattened_area(pts, rng=seed).area_m2
        assert flattened_area(pts, fit=fit, alpha=0.02).area_m2 == flattened_area(pts, alpha=0.02, rng=seed).area_m2
        a, b = leaf_traits(pts, fit=fit), leaf_traits(pts, rng=seed)
        assert (a.length_m, a.max_width_m, a.inclination_deg, a.coverage) == (
            b.length_m,
            b.max_width_m,
            b.inclination_deg,
            b.coverage,
        )
    with pytest.raises(UsageError, match="fit"):
        flattened_area(pts[1:], fit=fit)


@pytest.mark.parametrize("seed", [0, 1])
def test_outline_kernels_are_the_numpy_expressions(seed):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import Delaunay

    from laiflow.geometry.area.lattice import triangle_areas
    from laiflow.geometry.leaf.outline import cut_boundary, dropped_groups, surface_areas, triangle_shapes

    gen = np.random.default_rng(seed)
    st = gen.random((800, 2)) * [0.5, 0.08]
    st = st[np.hypot((st[:, 0] - 0.25) / 0.05, (st[:, 1] - 0.04) / 0.02) > 1]  # a hole
    dt = Delaunay(st)
    tri, nb = dt.simplices.astype(np.int64), dt.neighbors.astype(np.int64)
    a_max = 0.01
    p = st[tri]
    e = np.linalg.norm(p[:, [1, 2, 0]] - p[:, [2, 0, 1]], axis=2)
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    a2 = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    keep = e.prod(axis=1) <= 4.0 * a_max * np.maximum(a2, 1e-300)
    b2, k2 = triangle_shapes(st, tri, 4.0 * a_max)
    assert np.array_equal(a2, b2) and np.array_equal(keep, k2) and (~keep).sum() > 10
    xyz = np.c_[st, np.sin(7 * st[:, 0])]
    assert np.array_equal(surface_areas(xyz, tri), triangle_areas(xyz[tri]))
    # the same partition of the dropped triangles into groups, and the same groups on the hull
    drop = np.flatnonzero(~keep)
    pos = np.full(len(tri), -1)
    pos[drop] = np.arange(len(drop))
    o = nb[drop]
    ok = (o >= 0) & ~keep[np.maximum(o, 0)]
    r_, c_ = pos[np.repeat(drop, 3).reshape(-1, 3)[ok]], pos[o[ok]]
    _, ref = connected_components(coo_matrix((np.ones(len(r_)), (r_, c_)), shape=(len(drop),) * 2), directed=False)
    comp, outer = dropped_groups(nb, keep)
    assert np.all(comp[keep] == -1)
    pairs = np.unique(np.c_[ref, comp[drop]], axis=0)
    assert len(pairs) == len(np.unique(ref)) == len(np.unique(comp[drop]))
    ref_outer = np.zeros(ref.max() + 1, bool)
    ref_outer[ref[(nb[drop] < 0).any(axis=1)]] = True
    assert np.array_equal(ref_outer[pairs[:, 0]], outer[pairs[:, 1]]) and (~outer).any()
    # the cuts of a boundary polyline
    bd = np.c_[np.arange(len(st) - 1), np.arange(1, len(st))][:300]
    vg = gen.random(len(st)) * 1e-3
    q = np.r_[np.linspace(-0.01, 0.51, 97), st[bd[:5, 0], 0]]
    a, b = st[bd[:, 0]], st[bd[:, 1]]
    lo, hi = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    cut = (lo[:, None] <= q[None, :]) & (q[None, :] < hi[:, None])
    f = (q[None, :] - a[:, :1]) / np.where(hi > lo, b[:, 0] - a[:, 0], 1.0)[:, None]
    tq = a[:, 1:2] + f * (b[:, 1] - a[:, 1])[:, None]
    gq = vg[bd[:, :1]] + f * (vg[bd[:, 1]] - vg[bd[:, 0]])[:, None]
    il, ir = np.argmin(np.where(cut, tq, np.inf), axis=0), np.argmax(np.where(cut, tq, -np.inf), axis=0)
    col = np.arange(len(q))
    left, right = tq[il, col] - gq[il, col], tq[ir, col] + gq[ir, col]
    miss = ~cut.any(axis=0)
    left[miss], right[miss] = np.nan, np.nan
    l2, r2 = cut_boundary(st, bd, vg, q)
    assert np.array_equal(left, l2, equal_nan=True) and np.array_equal(right, r2, equal_nan=True) and miss.any()
