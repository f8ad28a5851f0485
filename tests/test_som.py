"""Lattice area and the SOM leaf area (Section III-C) with its three fixes.

The plain-SOM bias table of ``laiflow/geometry/area/som.py`` is measured with the
same primitives as ``test_som_within_2_percent_on_every_primitive``.
"""

from __future__ import annotations

import time
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from laiflow.errors import InputError, UsageError
from laiflow.geometry.area.batch_som import batch_som, default_shape
from laiflow.geometry.area.lattice import lattice_area, lattice_triangles, triangle_areas
from laiflow.geometry.area.som import leaf_surface_area, som_lattice
from laiflow.synth import primitives as P

NOISE = 0.003  # 3 mm thickness noise
FLOATERS = 0.02

NAMES = list(P.SUITE)


@cache
def leaf(name: str, seed: int) -> P.LeafSample:
    return P.make_primitive(name, seed, noise_normal_m=NOISE, outlier_fraction=FLOATERS)


# --- lattice ------------------------------------------------------------------


def test_lattice_triangles_follow_fig7_order():
    v = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    tri = lattice_triangles(v)
    assert tri.shape == (4, 3, 3)
    # square (0, 0): a = 1 -> 2 -> 3 = (0,0), (0,1), (1,1); b = 3 -> 4 -> 1 = (1,1), (1,0), (0,0)
    assert np.array_equal(tri[0], v[[0, 0, 1], [0, 1, 1]])
    assert np.array_equal(tri[2], v[[1, 1, 0], [1, 0, 0]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lattice_area_exact_on_planar_lattice(seed):
    gen = np.random.default_rng(seed)
    r, c, a, b = 9, 6, 0.7, 0.3
    u, v = np.meshgrid(np.linspace(0, a, r), np.linspace(0, b, c), indexing="ij")
    # jitter interior nodes inside the plane: a planar lattice's area is its outline's
    u[1:-1, 1:-1] += gen.uniform(-0.2, 0.2, (r - 2, c - 2)) * a / (r - 1)
    v[1:-1, 1:-1] += gen.uniform(-0.2, 0.2, (r - 2, c - 2)) * b / (c - 1)
    rot = Rotation.random(random_state=seed).as_matrix()
    grid = np.stack([u, v, np.zeros_like(u)], -1) @ rot.T + gen.normal(size=3)
    assert lattice_area(grid) == pytest.approx(a * b, rel=1e-12)
    assert triangle_areas(lattice_triangles(grid)).sum() == pytest.approx(a * b, rel=1e-12)


@pytest.mark.parametrize("n_arc", [4, 16, 64])
def test_lattice_area_exact_on_bent_lattice(n_arc):
    # nodes on a cylinder: every square is a planar rectangle chord x width
    R, ang, w = 0.3, 2.0, 0.1
    th = np.linspace(0, ang, n_arc + 1)
    y = np.linspace(0, w, 5)
    grid = np.stack(np.broadcast_arrays(R * np.sin(th)[:, None], y[None, :], R * np.cos(th)[:, None]), -1)
    chord = 2 * R * np.sin(ang / n_arc / 2)
    assert lattice_area(grid) == pytest.approx(n_arc * chord * w, rel=1e-12)


def test_lattice_rejects_bad_shape():
    with pytest.raises(ValueError, match=r"\(R, C, 3\)"):
        lattice_area(np.zeros((1, 4, 3)))


# --- SOM ----------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_som_within_2_percent_on_every_primitive(name, seed):
    lf = leaf(name, seed)
    res = leaf_surface_area(lf.points)
    # holes default to "fill" (missing texture): the truth is the filled area
    assert res.area_m2 == pytest.approx(lf.area_filled_m2, rel=0.02)
    r, c, _ = res.lattice.shape
    assert res.diagnostics["shape"] == (r, c) and c % 2 == 1
    assert res.diagnostics["thickness_m"] == pytest.approx(NOISE, rel=0.25)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_som_keeps_real_holes_out(seed):
    lf = leaf("holes", seed)
    res = leaf_surface_area(lf.points, holes="keep")
    # real holes cost up to ~1 % more than filled ones: their polygons take in
    # the sampling bays of the rim (hole area measured 1-12 % high)
    assert res.area_m2 == pytest.approx(lf.area_m2, rel=0.03)
    assert res.diagnostics["hole_area_m2"] == pytest.approx(lf.area_filled_m2 - lf.area_m2, rel=0.15)


@pytest.mark.parametrize("name", ["flat", "bent", "maize"])
def test_plain_som_shrinks_and_the_fixes_matter(name):
    lf = leaf(name, 0)
    truth = lf.area_filled_m2
    plain = leaf_surface_area(lf.points, init="pca").area_m2
    frame_only = leaf_surface_area(lf.points, border=False, project=False).area_m2
    fixed = leaf_surface_area(lf.points).area_m2
    assert plain < 0.9 * truth  # the documented plain-SOM shrinkage (> 10 %)
    assert frame_only < 0.9 * truth  # the boundary, not the init, is the main bias
    assert fixed == pytest.approx(truth, rel=0.02)


def test_projection_removes_thickness_inflation():
    lf = leaf("maize", 1)
    rough = leaf_surface_area(lf.points, project=False).area_m2
    smooth = leaf_surface_area(lf.points).area_m2
    assert rough > 1.015 * lf.area_m2  # a lattice following the 3 mm noise is too big
    assert smooth == pytest.approx(lf.area_m2, rel=0.02)


def test_som_deterministic_for_a_seed():
    pts = leaf("maize", 2).points
    a, b = leaf_surface_area(pts, rng=3), leaf_surface_area(pts, rng=3)
    assert np.array_equal(a.lattice, b.lattice) and a.area_m2 == b.area_m2
    assert np.array_equal(som_lattice(pts, rng=3), som_lattice(pts, rng=3))


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shift=st.floats(-50.0, 50.0))
def test_som_rotation_translation_invariant(seed, shift):
    lf = leaf("folded", 0)
    rot = Rotation.random(random_state=seed % 1000).as_matrix()
    moved = lf.points @ rot.T + np.array([shift, -2 * shift, 0.5 * shift])
    assert leaf_surface_area(moved).area_m2 == pytest.approx(leaf_surface_area(lf.points).area_m2, rel=5e-3)


@pytest.mark.parametrize("scale", [1e-3, 10.0, 1000.0])
def test_som_scale_equivariant(scale):
    lf = leaf("bent", 1)
    base = leaf_surface_area(lf.points).area_m2
    # not 1e-6: the margin-blur measurement counts points in windows, and float
    # rounding of the frame fit (~4e-7 at 1e-3) can move a point across a window edge
    assert leaf_surface_area(lf.points * scale).area_m2 == pytest.approx(base * scale**2, rel=2e-3)


def test_batch_som_converges_to_cell_means_without_neighbourhood():
    gen = np.random.default_rng(0)
    pts = np.concatenate([gen.normal(c, 0.01, (200, 3)) for c in ([0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0])])
    init = np.array([[[0.1, 0.1, 0], [0.1, 0.9, 0]], [[0.9, 0.1, 0], [0.9, 0.9, 0]]])
    w, bmu = batch_som(pts, init, iterations=5, sigma=(0.05, 0.05))
    assert np.allclose(w.reshape(4, 3), [pts[bmu == k].mean(axis=0) for k in range(4)], atol=1e-9)
    assert np.allclose(init, [[[0.1, 0.1, 0], [0.1, 0.9, 0]], [[0.9, 0.1, 0], [0.9, 0.9, 0]]])  # not mutated


def test_lattice_walk_finds_the_nearest_node_of_a_smooth_lattice():
    # on a regular grid the squared distance is convex in (row, column): the walk from any
    # start must end at the KD-tree's node, with ties broken towards the start only
    from scipy.spatial import cKDTree

    from laiflow.geometry.area.batch_som import walk_bmu

    gen = np.random.default_rng(3)
    r, c = 40, 7
    grid = np.stack(np.meshgrid(np.linspace(0, 0.5, r), np.linspace(-0.03, 0.03, c), indexing="ij"), -1)
    nodes = np.concatenate([grid, np.zeros((r, c, 1))], -1).reshape(-1, 3)
    pts = np.c_[gen.uniform(-0.02, 0.52, 3000), gen.uniform(-0.04, 0.04, 3000), gen.normal(0, 0.003, 3000)]
    exact = cKDTree(nodes).query(pts)[1]
    bmu = gen.integers(0, r * c, len(pts)).astype(np.int64)  # anywhere on the lattice
    walk_bmu(pts, nodes, r, c, bmu)
    d_walk = np.linalg.norm(pts - nodes[bmu], axis=1)
    d_exact = np.linalg.norm(pts - nodes[exact], axis=1)
    assert np.allclose(d_walk, d_exact, rtol=0, atol=1e-12)


def test_local_batch_som_trains_the_lattice_the_tree_does():
    lf = leaf("maize", 1)
    from laiflow.geometry.area.som import frame_grid
    from laiflow.geometry.leaf.outline import fit_once

    fit = fit_once(lf.points, rng=0)
    use = fit.coords.inlier
    w0, start = frame_grid(
        fit.frame, fit.coords.s[use], fit.coords.t[use], default_shape(fit.frame.length_m, 0.05, int(use.sum()))
    )
    w_tree, b_tree = batch_som(lf.points[use], w0, iterations=6)
    cell = np.median(np.linalg.norm(np.diff(w_tree, axis=0), axis=-1))
    # the frame's (s, t) guess of each point's node is already near it: the walk from it
    # ends where the tree search does for nearly every point, before any training
    first = batch_som(lf.points[use], w0, iterations=0, local=True, start=start)[1]
    exact = batch_som(lf.points[use], w0, iterations=0)[1]
    assert (start == exact).mean() < (first == exact).mean()
    assert (first == exact).mean() > 0.95
    for guess in (None, start):
        w_walk, b_walk = batch_som(lf.points[use], w0, iterations=6, local=True, start=guess)
        assert (b_walk == b_tree).mean() > 0.95  # measured 0.977 (the floaters far off the leaf differ)
        assert np.median(np.linalg.norm(w_walk - w_tree, axis=-1)) < 0.05 * cell
        assert lattice_area(w_walk) == pytest.approx(lattice_area(w_tree), rel=0.005)
    with pytest.raises(ValueError, match="local"):
        batch_som(lf.points[use], w0, start=start)


def test_default_shape_follows_aspect_and_density():
    assert default_shape(0.6, 0.05, 3000)[1] == 7
    r_long, r_short = default_shape(0.6, 0.05, 3000)[0], default_shape(0.2, 0.2, 3000)[0]
    assert r_long > r_short >= 21
    assert default_shape(0.6, 0.05, 600)[0] == 21  # few points: fewer rows


def test_som_errors():
    pts = leaf("flat", 0).points
    with pytest.raises(UsageError, match="init"):
        leaf_surface_area(pts, init="kmeans")
    with pytest.raises(UsageError, match="holes"):
        leaf_surface_area(pts, holes="maybe")
    with pytest.raises(InputError, match="at least 12"):
        leaf_surface_area(pts[:5])


def test_som_speed_3k_points():
    # CPU time, not wall time: the test machines are shared. The target is
    # 10 ms per leaf; measured ~60 ms CPU on a loaded 2-core box (see the report),
    # so this only catches a regression to super-linear work (5x headroom: the suite
    # itself runs two workers on two cores, and CPU time counts every KD-tree thread).
    pts = leaf("maize", 0).points
    leaf_surface_area(pts)
    times = []
    for _ in range(5):
        t0 = time.process_time()
        leaf_surface_area(pts)
        times.append(time.process_time() - t0)
    assert np.median(times) < 0.4


@pytest.mark.parametrize("seed", [0, 1])
def test_lattice_over_two_diverging_leaves_counts_only_the_leaves(seed):
    """Segmentation may leave a V of two leaves as one: the gap between them is not leaf."""
    from laiflow.geometry.area.lattice import lattice_area
    from laiflow.synth.primitives import flat_strip

    parts = []
    for sign in (-1, 1):
        lf = flat_strip(0.4, 0.05, n_points=2500, noise_normal_m=0.001, rng=seed + (sign > 0))
        p = lf.points - lf.points.min(axis=0) * [1, 0, 0]  # base at x = 0
        p[:, 1] -= p[:, 1].mean()
        a = np.radians(25 * sign)
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        parts.append((p @ rot.T, lf.area_m2))
    pts = np.vstack([p for p, _ in parts])
    truth = sum(a for _, a in parts)
    # SKF gives the midrib of one of them; the other hangs off it as "width".
    a = np.radians(-25)
    midrib = np.outer(np.linspace(0, 0.4, 30), [np.cos(a), np.sin(a), 0.0])
    res = leaf_surface_area(pts, midrib=midrib, rng=seed)
    assert res.area_m2 == pytest.approx(truth, rel=0.10)
    assert lattice_area(res.lattice) > 1.3 * truth  # the whole lattice spans the gap
    assert res.diagnostics["n_unsupported_cells"] > 0


def test_supported_cells_is_exact_over_wide_filled_triangles():
    # a square frame of points around a 6 x 6 cm filled gap (spanned by a few wide
    # triangles): a square counts when its centre is within the reach of a point or
    # inside any triangle, however far that triangle's corners are
    from types import SimpleNamespace

    from scipy.spatial import Delaunay

    from laiflow.geometry.area.som import supported_cells

    sp = 0.002
    g = np.arange(-0.05, 0.05 + 1e-9, sp)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    st_ = np.c_[xx.ravel(), yy.ravel()]
    st_ = st_[np.max(np.abs(st_), axis=1) > 0.03]  # the hole
    dt = Delaunay(st_)
    outline = SimpleNamespace(st=st_, triangles=dt.simplices)
    gen = np.random.default_rng(0)
    ns, nt = np.sort(gen.uniform(-0.07, 0.07, (40, 9)), axis=0), np.sort(gen.uniform(-0.07, 0.07, (40, 9)), axis=1)
    got = supported_cells(ns, nt, outline, spacing=sp)
    cs = 0.25 * (ns[:-1, :-1] + ns[:-1, 1:] + ns[1:, 1:] + ns[1:, :-1])
    ct = 0.25 * (nt[:-1, :-1] + nt[:-1, 1:] + nt[1:, 1:] + nt[1:, :-1])
    q = np.c_[cs.ravel(), ct.ravel()]
    near = np.min(np.linalg.norm(q[:, None] - st_[None], axis=2), axis=1) <= 3 * sp
    want = (near | (dt.find_simplex(q) >= 0)).reshape(cs.shape)
    assert (want & ~near.reshape(cs.shape)).sum() > 10  # the gap's centres are tested
    assert (~want).sum() > 10  # and some lie off the leaf
    np.testing.assert_array_equal(got, want)
    # without the triangles only the reach counts
    none = supported_cells(ns, nt, SimpleNamespace(st=st_, triangles=np.zeros((0, 3), int)), spacing=sp)
    np.testing.assert_array_equal(none, near.reshape(cs.shape))


def test_supported_cells_is_the_kdtree_and_triangle_test():
    """The compiled test answers as the cKDTree query plus the wide-triangle test it replaced."""
    from scipy.spatial import cKDTree

    from laiflow.geometry.area.som import supported_cells
    from laiflow.geometry.leaf.outline import leaf_outline

    def ref(ns, nt, outline, spacing, reach_spacings=3.0):
        cs = 0.25 * (ns[:-1, :-1] + ns[:-1, 1:] + ns[1:, 1:] + ns[1:, :-1])
        ct = 0.25 * (nt[:-1, :-1] + nt[:-1, 1:] + nt[1:, 1:] + nt[1:, :-1])
        q = np.c_[cs.ravel(), ct.ravel()]
        st, tri = outline.st, outline.triangles
        reach = reach_spacings * spacing
        d, _ = cKDTree(st).query(q, distance_upper_bound=reach * (1 + 1e-9))
        ok = d <= reach
        todo = np.flatnonzero(~ok)
        x, y = st[:, 0][tri], st[:, 1][tri]
        x0, x1, x2 = x.T
        y0, y1, y2 = y.T
        ax, ay, bx, by, cx, cy = x1 - x0, y1 - y0, x2 - x1, y2 - y1, x0 - x2, y0 - y2
        e2 = (ax * ax + ay * ay) * (bx * bx + by * by) * (cx * cx + cy * cy)
        big = st[tri[e2 > (reach * 2.0 * np.abs(ax * by - ay * bx)) ** 2]]
        a, b, c = big[None, :, 0], big[None, :, 1], big[None, :, 2]
        p = q[todo][:, None, :]

        def cross(u, v):
            return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

        c1, c2, c3 = cross(b - a, p - a), cross(c - b, p - b), cross(a - c, p - c)
        ok[todo] = (((c1 >= 0) & (c2 >= 0) & (c3 >= 0)) | ((c1 <= 0) & (c2 <= 0) & (c3 <= 0))).any(axis=1)
        return ok.reshape(cs.shape)

    gen = np.random.default_rng(0)
    s, t = gen.uniform(0, 0.5, 1500), gen.uniform(-0.04, 0.04, 1500)
    keep = (np.hypot(s - 0.25, t) > 0.03) & (np.abs(t) < 0.04 * (1 - s))  # a hole and a tapering tip
    ol = leaf_outline(s[keep], t[keep], spacing=0.005)
    for spacing in (0.002, 0.005, 0.02):
        ns, nt = gen.uniform(-0.05, 0.55, (25, 7)), gen.uniform(-0.08, 0.08, (25, 7))
        got = supported_cells(ns, nt, ol, spacing=spacing)
        assert np.array_equal(got, ref(ns, nt, ol, spacing))
        assert got.any() and (spacing > 0.002 or not got.all())
