"""The working set of dense leaves (a Bernoulli thinning) and the one-table spacing/slab test."""

from __future__ import annotations

import time
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laiflow.errors import UsageError
from laiflow.geometry.area.som import leaf_surface_area
from laiflow.geometry.leaf.fit import fit_leaf
from laiflow.geometry.leaf.outline import flattened_area
from laiflow.geometry.leaf.working_set import LEAF_POINTS, slab_inliers, spacing_and_slab, surface_spacing, working_set
from laiflow.synth import primitives as P
from laiflow.synth.leaf import LeafParams


@cache
def dense(seed: int, n: int = 30000) -> P.LeafSample:
    return P.maize_blade(
        LeafParams(length_m=0.7, max_width_m=0.08), n_points=n, noise_normal_m=0.002, outlier_fraction=0.01, rng=seed
    )


# --- working_set ----------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_working_set_is_a_uniform_thinning_to_the_budget(seed):
    gen = np.random.default_rng(seed)
    pts = gen.uniform(-1.0, 1.0, (40000, 3))
    idx = working_set(pts, max_points=2000, rng=seed)
    assert np.all(np.diff(idx) > 0) and idx[0] >= 0 and idx[-1] < len(pts)
    assert abs(len(idx) - 2000) < 5 * np.sqrt(2000)  # binomial(40000, 0.05)
    # every region keeps the same share (a thinning, not a resampling by density)
    octant = (pts[idx] > 0) @ np.array([1, 2, 4])
    share = np.bincount(octant, minlength=8) / len(idx)
    assert np.all(np.abs(share - 1 / 8) < 5 * np.sqrt((1 / 8) * (7 / 8) / len(idx)))
    # the salt comes from rng: another seed, another (equally uniform) set
    assert not np.array_equal(working_set(pts, max_points=2000, rng=seed + 10), idx)


def test_working_set_keeps_small_leaves_whole_and_checks_the_budget():
    pts = np.random.default_rng(0).normal(size=(500, 3))
    np.testing.assert_array_equal(working_set(pts, max_points=500), np.arange(500))
    np.testing.assert_array_equal(working_set(pts, max_points=None), np.arange(500))
    with pytest.raises(UsageError, match="max_points"):
        working_set(pts, max_points=0)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10**6), scale=st.sampled_from([1e-3, 1.0, 37.0]), shift=st.floats(-100.0, 100.0))
def test_working_set_ignores_row_order_scale_and_translation(seed, scale, shift):
    gen = np.random.default_rng(seed)
    pts = gen.normal(size=(3000, 3))
    idx = working_set(pts, max_points=400, rng=7)
    perm = gen.permutation(len(pts))
    again = perm[working_set(pts[perm], max_points=400, rng=7)]
    np.testing.assert_array_equal(np.sort(again), idx)
    # a copy scaled and moved by up to 100 leaf sizes (float rounding may flip a grid
    # cell of 2**-24 of the extent, far out, where the moved coordinates lose bits)
    moved = working_set((pts + shift) * scale, max_points=400, rng=7)
    assert len(np.setxor1d(moved, idx)) <= 2


def _rotation(gen):
    q = gen.normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    return np.array(
        [
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
        ]
    )


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_working_set_ignores_the_pose_of_the_leaf(seed):
    # an elongated, thin, skewed cloud like a leaf: a rotated and moved copy keeps the same points
    gen = np.random.default_rng(seed)
    s = gen.uniform(0.0, 1.0, 9000) ** 1.3
    pts = np.c_[0.6 * s, 0.05 * np.sin(3 * s) * gen.uniform(-1, 1, 9000), 0.002 * gen.normal(size=9000) + 0.04 * s**2]
    idx = working_set(pts, max_points=2000, rng=seed)
    for _ in range(3):
        moved = pts @ _rotation(gen).T + gen.normal(size=3) * 5.0
        assert len(np.setxor1d(working_set(moved, max_points=2000, rng=seed), idx)) <= 2


@pytest.mark.parametrize("seed", [0, 1])
def test_a_dense_leaf_measures_the_same_in_any_pose(seed):
    # above the working-set budget the area rests on a subset: it must not be redrawn by a
    # rotation (it was: a median 1.2 % per leaf over truth leaves of 1-6 plant scenes)
    from laiflow.geometry.area.som import leaf_surface_area
    from laiflow.synth.primitives import maize_blade

    gen = np.random.default_rng(seed)
    pts = maize_blade(n_points=4 * LEAF_POINTS, noise_normal_m=0.001, rng=seed).points
    a0 = leaf_surface_area(pts, rng=0).area_m2
    for _ in range(2):
        a1 = leaf_surface_area(pts @ _rotation(gen).T + gen.normal(size=3), rng=0).area_m2
        assert a1 == pytest.approx(a0, rel=1e-3)  # the same subset; float paths differ by ~1e-4 at most


def test_working_set_counts_distinct_locations():
    pts = np.random.default_rng(3).normal(size=(6000, 3))
    twice = np.repeat(pts, 2, axis=0)
    a = working_set(pts, max_points=1000, rng=0)
    b = working_set(twice, max_points=1000, rng=0)
    # copies stay together, and the budget counts locations: the same locations are kept
    np.testing.assert_array_equal(b[::2] // 2, a)
    np.testing.assert_array_equal(b[1::2] // 2, a)


# --- dense leaves ---------------------------------------------------------------


def test_dense_leaf_coords_cover_only_the_working_set():
    lf = dense(0)
    fr, lc = fit_leaf(lf.points)
    have = np.isfinite(lc.s)
    assert abs(have.sum() - LEAF_POINTS) < 5 * np.sqrt(LEAF_POINTS)
    assert np.isfinite(lc.t[have]).all() and np.isnan(lc.h[~have]).all()
    assert not lc.inlier[~have].any() and lc.inlier[have].mean() > 0.95
    # the frame's spacing is the working set's: sqrt(N / M) times the full set's
    full = fit_leaf(lf.points, max_points=None)[0]
    assert fr.spacing_m / full.spacing_m == pytest.approx(np.sqrt(len(lf.points) / have.sum()), rel=0.1)
    # the length from a subset: one draw is within a few per cent (sd 0.8 % over salts), and the
    # thinning does not shorten the leaf by more than ~1 % on average (measured: -0.5 %)
    lengths = np.array([fit_leaf(lf.points, rng=k)[0].length_m for k in range(8)]) / full.length_m - 1
    assert np.abs(lengths).max() < 0.03 and abs(lengths.mean()) < 0.01
    assert fr.sigma_h_m == pytest.approx(full.sigma_h_m, rel=0.1)


def test_dense_leaf_areas_stay_on_the_truth():
    """Thinning 30 000 points to the working set moves neither estimator off the truth
    (measured, seeds 0-5: SOM -2.5 to +0.1 %, flattened -2.6 to -0.2 %; seed 2's blade is
    -2.0 % on its first 3000 points too)."""
    err = []
    for seed in (0, 1, 2):
        lf = dense(seed)
        som, flat = leaf_surface_area(lf.points, rng=seed).area_m2, flattened_area(lf.points, rng=seed).area_m2
        err.append([som / lf.area_m2 - 1, flat / lf.area_m2 - 1])
    e = np.array(err)
    assert np.abs(e).max() < 0.03
    assert np.abs(e.mean(axis=0)).max() < 0.015


def test_som_cost_does_not_grow_with_density():
    """Generous guard for a loaded CI: 30 000 points cost about what 3000 do (CPU time, same process)."""
    small, big = dense(0, 3000).points, dense(0).points

    def cpu(p: np.ndarray) -> float:
        best = np.inf
        for _ in range(3):
            t = time.process_time()
            leaf_surface_area(p)
            best = min(best, time.process_time() - t)
        return best

    cpu(small)
    assert cpu(big) < 3.0 * cpu(small) + 0.05


# --- spacing_and_slab -----------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("dupes", [False, True])
def test_spacing_and_slab_equal_the_two_functions(seed, dupes):
    gen = np.random.default_rng(seed)
    n = 1500
    s, t = gen.uniform(0, 0.4, n), gen.uniform(-0.03, 0.03, n)
    h = gen.normal(0, 0.002, n)
    h[gen.random(n) < 0.03] += 0.03  # floaters off the slab
    s[:40] += 1.0  # an isolated patch: few near neighbours of its own
    if dupes:
        s, t, h = np.repeat(s, 2), np.repeat(t, 2), np.repeat(h, 2)
    near = np.abs(h) <= 0.007
    sp, inl = spacing_and_slab(s, t, h, near, sigma_h=0.002)
    sp0 = surface_spacing(np.column_stack([s[near], t[near]]))
    assert sp == sp0
    np.testing.assert_array_equal(inl, slab_inliers(s, t, h, spacing=sp0, sigma_h=0.002))


# --- the grid kNN table and the one-partition quantile ------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 10_000),
    st.integers(1, 400),
    st.sampled_from(["square", "strip", "line", "clusters", "lattice"]),
    st.integers(1, 14),
)
def test_grid_knn_is_the_kdtree_table(seed, n, shape, k):
    from scipy.spatial import cKDTree

    from laiflow.geometry._core.knn2d import knn_self_2d

    gen = np.random.default_rng(seed)
    if shape == "square":
        pts = gen.random((n, 2))
    elif shape == "strip":
        pts = gen.random((n, 2)) * [0.7, 0.01]
    elif shape == "line":
        pts = np.c_[gen.random(n), np.zeros(n)]
    elif shape == "clusters":
        pts = np.r_[gen.normal(size=(n // 2, 2)) * 1e-3, gen.random((n - n // 2, 2)) * 5.0]
    else:  # exact ties everywhere
        m = int(np.ceil(np.sqrt(n)))
        pts = 0.01 * np.stack(np.meshgrid(np.arange(m), np.arange(m)), -1).reshape(-1, 2)[:n].astype(float)
    d0, i0 = cKDTree(pts).query(pts, k=k)
    d0, i0 = d0.reshape(n, k), i0.reshape(n, k)
    d1, i1 = knn_self_2d(pts, k)
    assert np.array_equal(d0, d1)  # the same distances, bit for bit
    fin = np.isfinite(d0)
    assert np.array_equal(i1[~fin], np.full((~fin).sum(), n))
    # the same neighbours, up to the order of equal distances
    for r in np.flatnonzero((i0 != i1).any(axis=1)):
        assert np.array_equal(np.linalg.norm(pts[i1[r][fin[r]]] - pts[r], axis=1), d0[r][fin[r]])


@pytest.mark.parametrize("n", [1, 2, 3, 7, 100, 3201])
def test_one_partition_quantile_is_numpys(n):
    from laiflow.geometry.leaf.model import partition_quantile

    gen = np.random.default_rng(n)
    for x in (gen.normal(size=n), np.round(gen.normal(size=n), 1), gen.exponential(size=n) * 1e-4):
        for q in (0.0, 0.005, 0.5, 0.9, 0.95, 0.995, 1.0, [0.005, 0.995], [0.1, 0.3, 0.7, 0.9]):
            a, b = np.quantile(x, q), partition_quantile(x, q)
            assert np.array_equal(a, b) and np.shape(a) == np.shape(b)
    x = gen.normal(size=n)
    x[0] = np.nan
    assert np.isnan(partition_quantile(x, [0.1, 0.9])).all()


def test_grid_hash_is_the_numpy_splitmix():
    from laiflow.geometry.leaf.working_set import grid_hash

    # SplitMix64's odd multipliers, one per axis
    m1, m2, m3 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9)

    def ref(pts, salt):
        lo = pts.min(axis=0)
        ext = max(float(np.max(pts.max(axis=0) - lo)), 1e-300)
        b = np.floor((pts - lo) * ((2.0**24 + 0.5) / ext)).astype(np.int64).view(np.uint64)
        x = (b[:, 0] * m1) ^ (b[:, 1] * m2) ^ (b[:, 2] * m3) ^ np.uint64(salt)
        x ^= x >> np.uint64(30)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x *= np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
        return (x >> np.uint64(11)).astype(np.float64) * 2.0**-53

    gen = np.random.default_rng(3)
    for n in (1, 2, 17, 5000):
        for scale in (1e-3, 1.0, 1e3):
            pts = gen.normal(size=(n, 3)) * scale + gen.normal(size=3) * 10
            for salt in (0, 1, 2**63 - 1):
                assert np.array_equal(grid_hash(pts, salt), ref(pts, salt))


def test_table_kernels_and_robust_end_are_the_numpy_expressions():
    from laiflow.geometry.leaf.margins import robust_end
    from laiflow.geometry.leaf.working_set import first_in, neighbour_median

    gen = np.random.default_rng(5)
    for k in (2, 3, 9, 13, 14, 17, 34):  # the sorting network of every median width up to 33
        h = gen.normal(size=4000)
        h[::7] = np.round(h[::7], 1)  # ties
        idx = gen.integers(0, 4000, (4000, k))
        assert np.array_equal(neighbour_median(h, idx), np.median(h[idx[:, 1:]], axis=1))
    dist = np.sort(gen.random((3000, 13)), axis=1)
    idx = gen.integers(0, 3000, (3000, 13))
    member = gen.random(3000) < 0.2
    for need in (1, 2):
        d = np.where(member[idx[:, 1:]], dist[:, 1:], np.inf)
        assert np.array_equal(first_in(dist, idx, member, need), np.sort(d, axis=1)[:, :need])

    def end_ref(x, side=1, k=3):  # robust_end as it sorted the whole sample
        v = np.sort(np.asarray(x, float) * side)[::-1]
        k = int(min(k, v.size))
        m = int(min(v.size, max(10 * k, v.size // 40)))
        if m - k < 3:
            return float(side * v[0])
        j = np.arange(k, m + 1, dtype=float)
        y = v[k - 1 : m]
        p = np.linspace(0.5, 1.0, 11)[:, None]
        z = j[None, :] ** p
        zc = z - z.mean(axis=1, keepdims=True)
        slope = -np.sum(zc * (y - y.mean()), axis=1) / np.sum(zc * zc, axis=1)
        e = y.mean() + slope * z.mean(axis=1)
        res = np.sum((y[None, :] - (e[:, None] - slope[:, None] * z)) ** 2, axis=1)
        best = int(np.argmin(np.where(slope >= 0, res, np.inf))) if np.any(slope >= 0) else 0
        cap = v[0] + 3.0 * (v[0] - v[k - 1])
        return float(side * np.clip(e[best], v[k - 1], cap))

    for n in (1, 5, 40, 3000):
        x = gen.uniform(0, 1, n) ** 0.5
        for side in (1, -1):
            assert robust_end(x, side=side) == end_ref(x, side=side)


def test_band_edges_are_per_band_order_statistics():
    """band_edges (one sort for all bands) against each band sorted on its own, ties and NaN included."""
    from laiflow.geometry.leaf.margins import band_edges

    def stat(v, p):  # the plotting-position order statistic of one sorted band
        pos = min(max(p * (len(v) + 1) - 1, 0), len(v) - 1)
        lo = int(np.floor(pos))
        hi = min(lo + 1, len(v) - 1)
        return v[lo] + (pos - np.floor(pos)) * (v[hi] - v[lo])

    gen = np.random.default_rng(2)
    for m, nb in ((5, 1), (400, 12), (3000, 40)):
        s, t = gen.uniform(-0.05, 1.05, m), np.round(gen.normal(0, 0.03, m), 3)
        t[gen.integers(0, m, 2)] = np.nan
        bounds = np.linspace(0, 1, nb + 1)
        left, right, count = band_edges(s, t, bounds, min_points=1)
        perm = gen.permutation(m)
        for got, again in zip((left, right, count), band_edges(s[perm], t[perm], bounds, min_points=1)):
            assert np.array_equal(got, again, equal_nan=True)
        for b in range(nb):
            v = np.sort(t[(s >= bounds[b]) & (s < bounds[b + 1])])
            assert count[b] == len(v)
            if len(v):
                q10, q30, q70, q90 = (stat(v, p) for p in (0.1, 0.3, 0.7, 0.9))
                # (band_edges interpolates at positions offset by the band's start: equal to rounding)
                assert np.allclose(
                    [left[b], right[b]],
                    [q10 - 0.5 * (q30 - q10), q90 + 0.5 * (q90 - q70)],
                    rtol=1e-12,
                    atol=1e-15,
                    equal_nan=True,
                )
