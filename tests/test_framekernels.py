"""The compiled leaf-frame loops give the numpy expressions' results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.leaf.fit import fit_leaf
from laiflow.geometry.leaf.model import LeafFrame, hat_weights, unit_rows
from laiflow.synth import primitives as P

# --- the numpy reference (the LeafFrame methods before they were compiled) -----


def _basis(b):
    ab = np.abs(b)
    return np.stack([np.ones_like(b), b, ab, b * b, b * ab], axis=-1)


def _foot(b, n, coef):
    """Foot on the profile ``n = g(b)`` of each (b, n) point (one Gauss-Newton step), and the signed distance."""
    ab = np.abs(b)
    g = np.sum(_basis(b) * coef, axis=-1)
    dg = coef[..., 1] + coef[..., 2] * np.sign(b) + 2 * coef[..., 3] * b + 2 * coef[..., 4] * ab
    q = 1.0 + dg * dg
    return b + (n - g) * dg / q, (n - g) / np.sqrt(q)


def _lerp(values, i, w):
    if len(values) == 1:
        return np.repeat(values, len(i), axis=0)
    return values[i] * (1 - w)[:, None] + values[i + 1] * w[:, None]


def _arc(b, coef):
    sg = np.where(b < 0, -1.0, 1.0)
    alpha = coef[:, 1] + sg * coef[:, 2]
    beta = 2.0 * (coef[:, 3] + sg * coef[:, 4])

    def F(x):
        return 0.5 * (x * np.sqrt(1 + x * x) + np.arcsinh(x))

    small = np.abs(beta * b) < 1e-6
    safe = np.where(small, 1.0, beta)
    exact = (F(alpha + beta * b) - F(alpha)) / safe
    mid = b * np.sqrt(1 + (alpha + 0.5 * beta * b) ** 2)
    return np.where(small, mid, exact), alpha, beta


def ref_curve(fr, s):
    ds, dc, dt = fr._ds, fr._dc, fr._dt
    i, w = hat_weights(s, ds)
    c, T = _lerp(dc, i, w), unit_rows(_lerp(dt, i, w))
    sc = np.clip(s, ds[0], ds[-1])
    out = s != sc
    if out.any():
        c[out] += (s - sc)[out, None] * T[out]
    return c, T


def ref_frame(fr, s):
    c, T = ref_curve(fr, s)
    i, w = hat_weights(s, fr.s_knots)
    B = _lerp(fr.across, i, w)
    B = unit_rows(B - np.sum(B * T, axis=1, keepdims=True) * T)
    N = np.cross(T, B)
    j, v = hat_weights(s, fr.s_profile)
    return c, T, B, N, _lerp(fr.profile, j, v)


def ref_project(fr, pts):
    """The foot on the dense table's polyline (what LeafFrame.project gave before the normal-plane foot)."""
    ds, dc, dt = fr._ds, fr._dc, fr._dt
    from scipy.spatial import cKDTree

    _, j = cKDTree(dc).query(pts)
    h = ds[1] - ds[0]
    best = ds[j] + np.sum((pts - dc[j]) * dt[j], axis=1)
    lo = np.clip(np.where(best < ds[j], j - 1, j), 0, len(ds) - 2)
    seg = dc[lo + 1] - dc[lo]
    u = np.sum((pts - dc[lo]) * seg, axis=1) / np.maximum(np.sum(seg * seg, axis=1), 1e-300)
    inner = ((u >= 0) | (lo > 0)) & ((u <= 1) | (lo < len(ds) - 2))
    u = np.clip(u, 0.0, 1.0)
    return np.where(inner, ds[lo] + u * h, best)


def ref_local_at(fr, pts, s):
    c, _, B, N, coef = ref_frame(fr, s)
    r = pts - c
    b, n = np.sum(r * B, axis=1), np.sum(r * N, axis=1)
    bf, h = _foot(b, n, coef)
    return s, _arc(bf, coef)[0], h


def ref_to_world(fr, s, t, h=None):
    c, _, B, N, coef = ref_frame(fr, s)
    b = t.copy()
    tol = 1e-13 * (1.0 + (float(np.abs(t).max()) if t.size else 0.0))
    for _ in range(5):
        arc, alpha, beta = _arc(b, coef)
        res = arc - t
        if not t.size or float(np.abs(res).max()) <= tol:
            break
        b = b - res / np.sqrt(1 + (alpha + beta * b) ** 2)
    g = np.sum(_basis(b) * coef, axis=1)
    if h is not None:
        g = g + h
    return c + b[:, None] * B + g[:, None] * N


def frames(seed: int) -> list[LeafFrame]:
    out = []
    for name in ("maize", "folded", "bent", "disc"):
        sm = P.make_primitive(name, seed, noise_normal_m=0.003, outlier_fraction=0.02)
        fr, _ = fit_leaf(sm.points, rng=seed)
        out.append(fr)
    # a frame on reversed (negative-stride) knot tables, as the base flip makes them
    fr = out[0]
    out.append(
        LeafFrame(
            -fr.s_knots[::-1],
            fr.centre[::-1],
            fr.across[::-1],
            fr.normal[::-1],
            fr.s_profile,
            fr.profile,
            fr.base_s,
            fr.tip_s,
            fr.spacing_m,
            fr.sigma_h_m,
        )
    )
    # the fit's provisional frames: one profile knot, no across directions
    k = len(fr.s_knots)
    out.append(
        LeafFrame(
            fr.s_knots, fr.centre, np.zeros((k, 3)), np.zeros((k, 3)), np.zeros(1), np.zeros((1, 5)), 0.0, 1.0, 0.0, 0.0
        )
    )
    return out


def sample_s(fr, gen):
    """3000 arc lengths over the knots and a fifth of their span past each end, the ends, a table point and 0."""
    lo, hi = fr.s_knots[0], fr.s_knots[-1]
    span = hi - lo
    return np.r_[gen.uniform(lo - 0.2 * span, hi + 0.2 * span, 3000), lo, hi, fr._ds[5], 0.0]


def same(a, b):
    return np.array_equal(a, b, equal_nan=True) and a.shape == b.shape


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_frame_loops_are_the_numpy_expressions(seed):
    gen = np.random.default_rng(seed)
    for fr in frames(seed):
        s = sample_s(fr, gen)
        t = gen.normal(0.0, 0.03, len(s))
        t[:4] = [0.0, -0.0, 1e-9, -0.2]
        h = gen.normal(0.0, 0.003, len(s))
        for a, b in zip(fr._curve(s), ref_curve(fr, s)):
            assert same(a, b)
        for a, b in zip(fr._frame(s), ref_frame(fr, s)):
            assert same(a, b)
        pts = ref_to_world(fr, s, t, h) if fr.profile.shape[0] > 1 else fr.centre[0] + gen.normal(0, 0.05, (len(s), 3))
        sp = fr.project(pts)
        # the foot in the moving frame's normal plane: near the polyline's foot (which differs from
        # it by less than a table step's turn times the distance), never a table vertex's s for a
        # whole wedge of points
        dist = np.linalg.norm(pts - fr._curve(sp)[0], axis=1)
        assert same(fr._distance(pts, sp), np.linalg.norm(pts - ref_curve(fr, sp)[0], axis=1))
        assert np.all(np.abs(sp - ref_project(fr, pts)) <= 0.02 * dist + 1e-12)
        for a, b in zip(fr._local_at(pts, sp), ref_local_at(fr, pts, sp)):
            assert same(a, b)
        assert same(fr.to_world(s, t), ref_to_world(fr, s, t))
        assert same(fr.to_world(s, t, h), ref_to_world(fr, s, t, h))
        assert fr.to_world(s[:0], t[:0]).shape == (0, 3)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_fit_s_moment_and_offset_loops_are_the_numpy_expressions(seed):
    from laiflow.geometry.leaf.kernels import across_moments, profile_offsets

    gen = np.random.default_rng(seed)
    for fr in frames(seed):
        s = sample_s(fr, gen)
        pts = fr._curve(s)[0] + gen.normal(0.0, 0.03, (len(s), 3))
        core = gen.random(len(s)) < 0.9
        k = len(fr.s_knots)
        # the fit's numpy: offsets across the tangent, second moments per nearest knot by bincount
        c, T = fr._curve(s)
        r = pts - c
        r -= np.sum(r * T, axis=1, keepdims=True) * T
        i, w = hat_weights(s, fr.s_knots)
        j = np.where(w < 0.5, i, i + 1)[core]
        rc = r[core]
        cov = np.zeros((k, 3, 3))
        for a in range(3):
            for b in range(a, 3):
                cov[:, a, b] = cov[:, b, a] = np.bincount(j, rc[:, a] * rc[:, b], minlength=k)
        assert same(across_moments(pts, c, T, s, core, np.ascontiguousarray(fr.s_knots)), cov)
        c, _, B, N, _ = fr._frame(s)
        r = pts - c
        jj, ww = hat_weights(s, fr.s_profile)
        got = profile_offsets(pts, c, B, N, s, np.ascontiguousarray(fr.s_profile))
        for x, y in zip(got, (np.sum(r * B, axis=1), np.sum(r * N, axis=1), jj, ww)):
            assert same(x, y)


# --- the cross-section profile fit's normal equations and feet ------------------


def _profile_sample(seed):
    rng = np.random.default_rng(seed)
    n, n_prof = 2000, 6
    s_prof = np.linspace(0.0, 0.5, n_prof)
    j, w = hat_weights(rng.uniform(-0.05, 0.55, n), s_prof)
    b = rng.normal(0.0, 1.0, n)
    b[:5] = 0.0  # sign(0) = 0 in the slope
    wgt = np.where(rng.random(n) < 0.2, 0.0, rng.random(n))
    return (
        b,
        w,
        np.ascontiguousarray(j, dtype=np.int64),
        wgt,
        rng.normal(0.0, 0.3, n),
        n_prof,
        rng.normal(0, 1, (n_prof, 5)),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_profile_normal_equations_are_the_stacked_design_matrix_s(seed):
    from laiflow.geometry.leaf.kernels import profile_normal_equations

    b, w, j, wgt, rhs, n_prof, _ = _profile_sample(seed)
    ph = _basis(b)
    A = np.zeros((len(b), 5 * n_prof + 5))
    for p in range(len(b)):  # row p: phi (1 - w) at station j, phi w at station j + 1
        A[p, 5 * j[p] : 5 * j[p] + 5] = ph[p] * (1 - w[p])
        A[p, 5 * j[p] + 5 : 5 * j[p] + 10] = ph[p] * w[p]
    AtA, Atb = profile_normal_equations(b, w, j, wgt, rhs, n_prof)
    np.testing.assert_allclose(AtA, A.T @ (A * wgt[:, None]), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(Atb, A.T @ (wgt * rhs), rtol=1e-12, atol=1e-9)
    assert np.array_equal(AtA, AtA.T)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_profile_foot_is_the_foot_on_the_interpolated_profile(seed):
    from laiflow.geometry.leaf.kernels import profile_foot

    b, w, j, _, n, n_prof, cf = _profile_sample(seed)
    cpt = cf[j] * (1 - w)[:, None] + cf[np.minimum(j + 1, n_prof - 1)] * w[:, None]
    want_b, want_r = _foot(b, n, cpt)
    got_b, got_r = profile_foot(b, n, cf, j, w)
    np.testing.assert_allclose(got_b, want_b, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(got_r, want_r, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1])
def test_projection_recovers_the_s_a_surface_point_was_put_at(seed):
    gen = np.random.default_rng(seed)
    for fr in frames(seed)[:5]:
        s = gen.uniform(fr.base_s, fr.tip_s, 5000)
        t = gen.normal(0.0, 0.02, len(s))
        h = gen.normal(0.0, 0.003, len(s))
        sp = fr.project(fr.to_world(s, t, h))
        np.testing.assert_allclose(sp, s, rtol=0, atol=1e-12)
        assert len(np.unique(sp)) == len(sp)  # no wedge of points at one table vertex
        # beyond the ends the midrib continues straight
        ds, dc, dt = fr._ds, fr._dc, fr._dt
        d = gen.uniform(0.001, 0.05, 50)
        np.testing.assert_allclose(fr.project(dc[0] - d[:, None] * dt[0]), ds[0] - d, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fr.project(dc[-1] + d[:, None] * dt[-1]), ds[-1] + d, rtol=0, atol=1e-12)
