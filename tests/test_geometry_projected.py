"""Projection on the ground plane (Eq. 7) and projected leaf area on an occupancy grid."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from laiflow.geometry.area.projected import (
    DEFAULT_CELL_SIZE_M,
    occupancy_area,
    plane_basis,
    project_to_plane,
)

Z = np.array([0.0, 0.0, 1.0])
unit_vectors = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3)


def square(side, tilt_deg, *, centre=(0.0, 0.0, 0.0), axis=(1.0, 0.0, 0.0)):
    """Two triangles of a square of `side` in z=0, tilted by `tilt_deg` about `axis` (in-plane)."""
    q = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float) * side - side / 2
    q = Rotation.from_rotvec(math.radians(tilt_deg) * np.asarray(axis) / np.linalg.norm(axis)).apply(q) + centre
    return np.stack([q[[0, 1, 2]], q[[0, 2, 3]]])


def disc(centre, radius, segments=2048):
    """A fan of triangles covering a regular polygon that matches a disc to ~1e-6."""
    a = np.linspace(0, 2 * np.pi, segments + 1)
    rim = np.c_[radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)] + centre
    c = np.broadcast_to(np.asarray(centre, float), (segments, 3))
    return np.stack([c, rim[:-1], rim[1:]], axis=1)


def polygon_area(segments, radius):
    return 0.5 * segments * radius**2 * math.sin(2 * math.pi / segments)


def strips(gen, count, *, size=0.5):
    """Leaf-like tapered strips (as triangle strips) at random places and azimuths, in z=0."""
    out = []
    for _ in range(count):
        length, width = gen.uniform(0.2, 0.5) * size / 0.5, gen.uniform(0.03, 0.09)
        az, origin = gen.uniform(0, 2 * np.pi), gen.uniform(0, size, 2)
        s = np.linspace(0, 1, 40)
        w = width * np.sin(np.pi * s) ** 0.7
        rot = np.array([[math.cos(az), -math.sin(az)], [math.sin(az), math.cos(az)]])
        left = np.c_[length * s, w / 2] @ rot.T + origin
        right = np.c_[length * s, -w / 2] @ rot.T + origin
        for i in range(len(s) - 1):
            out += [[right[i], right[i + 1], left[i + 1]], [right[i], left[i + 1], left[i]]]
    t = np.asarray(out)
    return np.concatenate([t, np.zeros(t.shape[:2] + (1,))], axis=-1)


# --------------------------------------------------------------------------- projection
@settings(max_examples=30, deadline=None)
@given(normal=unit_vectors, seed=st.integers(0, 2**16))
def test_projection_is_orthogonal_and_idempotent(normal, seed):
    n = np.asarray(normal) / np.linalg.norm(normal)
    pts = np.random.default_rng(seed).normal(size=(50, 3)) * 10
    p = project_to_plane(pts, normal=normal)
    np.testing.assert_allclose(p @ n, 0, atol=1e-10)
    np.testing.assert_allclose(project_to_plane(p, normal=normal), p, atol=1e-10)
    residual = pts - p  # parallel to n
    np.testing.assert_allclose(np.cross(residual, n), 0, atol=1e-10)
    basis = plane_basis(normal)
    np.testing.assert_allclose(basis @ basis.T, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(basis @ n, 0, atol=1e-12)
    np.testing.assert_allclose(np.cross(basis[0], basis[1]), n, atol=1e-12)
    # in-plane coordinates are the same before and after projection
    np.testing.assert_allclose(pts @ basis.T, p @ basis.T, atol=1e-9)


def test_projection_leaves_input_alone():
    pts = np.arange(12, dtype=float).reshape(4, 3)
    before = pts.copy()
    project_to_plane(pts, normal=[0, 0, 2.0])
    np.testing.assert_array_equal(pts, before)
    np.testing.assert_allclose(project_to_plane(pts, normal=[0, 0, 2.0])[:, 2], 0)
    with pytest.raises(ValueError, match="non-zero"):
        project_to_plane(pts, normal=[0, 0, 0])


# --------------------------------------------------------------------------- occupancy
@pytest.mark.parametrize(
    ("side", "tilt", "cell", "tol"),
    [
        (1.0, 0.0, DEFAULT_CELL_SIZE_M, 0.01),
        (1.0, 40.0, DEFAULT_CELL_SIZE_M, 0.01),
        (1.0, 75.0, DEFAULT_CELL_SIZE_M, 0.01),
        (0.3, 40.0, DEFAULT_CELL_SIZE_M, 0.01),
        (0.3, 40.0, 0.0005, 0.002),
        (100.0, 40.0, 0.3, 0.01),  # other units, same relative cell
    ],
)
@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.3, 1.0, 0.0)])
def test_tilted_square_projects_to_cosine(side, tilt, cell, tol, axis):
    tris = square(side, tilt, centre=(0.123, -0.456, 0.7), axis=axis)
    res = occupancy_area(tris, normal=Z, cell_size=cell)
    exact = side**2 * math.cos(math.radians(tilt))
    assert res.area_m2 == pytest.approx(exact, rel=tol)
    assert res.area_m2 == pytest.approx(res.grid.sum() * cell**2)


@pytest.mark.parametrize("gap", [0.0, 0.05, 0.1, 0.15, 0.19])
@pytest.mark.parametrize("cell", [DEFAULT_CELL_SIZE_M, 0.001])
def test_two_discs_lens_union(gap, cell):
    r, seg = 0.1, 2048
    tris = np.vstack([disc((0.0, 0.0, 0.0), r, seg), disc((gap, 0.02, 0.0), r, seg)])
    d = math.hypot(gap, 0.02)
    lens = 2 * r**2 * math.acos(d / (2 * r)) - 0.5 * d * math.sqrt(4 * r**2 - d**2)
    exact = 2 * polygon_area(seg, r) - lens  # polygon vs disc differs by ~1e-6 relative
    res = occupancy_area(tris, normal=Z, cell_size=cell)
    assert res.area_m2 == pytest.approx(exact, rel=0.01 if cell > 0.002 else 0.002)
    # the union never exceeds the sum of the parts, and overlaps are counted once
    assert res.area_m2 < 2 * math.pi * r**2 - 0.9 * lens


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_triangles_against_fine_raster(seed):
    gen = np.random.default_rng(seed)
    centres = gen.uniform(0, 0.4, (800, 1, 3)) * [1, 1, 0.5]
    tris = centres + gen.normal(0, 0.02, (800, 3, 3))
    normal = gen.normal(size=3)
    normal[2] = abs(normal[2]) + 1.0
    coarse = occupancy_area(tris, normal=normal, cell_size=DEFAULT_CELL_SIZE_M)
    fine = occupancy_area(tris, normal=normal, cell_size=DEFAULT_CELL_SIZE_M / 10)
    assert coarse.area_m2 == pytest.approx(fine.area_m2, rel=0.01)
    # the union is well below the sum of projected triangle areas (they overlap a lot)
    proj = tris @ plane_basis(normal).T
    a, b = proj[:, 1] - proj[:, 0], proj[:, 2] - proj[:, 0]
    assert fine.area_m2 < 0.9 * 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()


def test_leaf_strips_at_default_cell():
    gen = np.random.default_rng(7)
    for _ in range(10):
        tris = strips(gen, 1)
        a, b = tris[:, 1, :2] - tris[:, 0, :2], tris[:, 2, :2] - tris[:, 0, :2]
        exact = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()  # one strip: no overlap
        assert occupancy_area(tris, normal=Z).area_m2 == pytest.approx(exact, rel=0.01)


def test_union_semantics_and_degenerate_triangles():
    sq = square(0.2, 0.0)
    split = np.stack(
        [  # the same square cut into 4 triangles around its centre
            [[-0.1, -0.1, 0], [0.1, -0.1, 0], [0, 0, 0]],
            [[0.1, -0.1, 0], [0.1, 0.1, 0], [0, 0, 0]],
            [[0.1, 0.1, 0], [-0.1, 0.1, 0], [0, 0, 0]],
            [[-0.1, 0.1, 0], [-0.1, -0.1, 0], [0, 0, 0]],
        ]
    ).astype(float)
    base = occupancy_area(sq, normal=Z).area_m2
    assert occupancy_area(split, normal=Z).area_m2 == pytest.approx(base, abs=4 * DEFAULT_CELL_SIZE_M**2)
    assert occupancy_area(np.vstack([sq, sq, sq[::-1]]), normal=Z).area_m2 == base
    vertical = square(0.2, 90.0)
    assert occupancy_area(vertical, normal=Z).area_m2 == 0.0
    assert occupancy_area(np.vstack([sq, vertical]), normal=Z).area_m2 == base
    empty = occupancy_area(np.zeros((0, 3, 3)), normal=Z)
    assert empty.area_m2 == 0.0 and empty.grid.size == 0


def test_grid_geometry():
    res = occupancy_area(square(0.1, 0.0, centre=(1.0, 2.0, 0.0)), normal=Z, cell_size=0.01)
    np.testing.assert_allclose(res.origin / 0.01, np.round(res.origin / 0.01), atol=1e-9)
    assert res.grid.shape == (10, 10) or res.grid.shape == (11, 11)
    j, i = np.nonzero(res.grid)
    centres = res.origin + (np.c_[i, j] + 0.5) * res.cell_size
    # every occupied centre lies in the square, in the basis of the result
    world = centres @ res.basis[:, :2]  # basis of +z is a permutation/sign of x, y
    assert np.all(np.abs(world - [1.0, 2.0]) <= 0.05 + 1e-12)
    assert res.grid.sum() == 100


def test_occupancy_errors():
    with pytest.raises(ValueError, match=r"\(T, 3, 3\)"):
        occupancy_area(np.zeros((4, 3)), normal=Z)
    with pytest.raises(ValueError, match="cell_size"):
        occupancy_area(square(1.0, 0.0), normal=Z, cell_size=0.0)
    with pytest.raises(ValueError, match="larger cell_size"):
        occupancy_area(square(1000.0, 0.0), normal=Z, cell_size=1e-3)
    with pytest.raises(ValueError, match="NaN"):
        occupancy_area(np.full((1, 3, 3), np.nan), normal=Z)


def test_occupancy_speed():
    gen = np.random.default_rng(1)
    centres = gen.random((100_000, 1, 3)) * [1.0, 1.0, 0.5]
    tris = centres + gen.normal(0, 0.01, (100_000, 3, 3))
    t0 = time.process_time()  # CPU seconds: other processes on a busy machine do not count
    res = occupancy_area(tris, normal=Z, cell_size=0.005)
    assert time.process_time() - t0 < 6.0  # ~0.3 s
    assert 0.9 < res.area_m2 < 1.2


@settings(max_examples=10, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    shift=st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3),
    seed=st.integers(0, 1000),
)
def test_occupancy_rigid_motion_invariance(rotvec, shift, seed):
    tris = strips(np.random.default_rng(seed), 6)
    tilt = Rotation.from_rotvec([0.3, -0.2, 0.0])
    tris, normal = tilt.apply(tris.reshape(-1, 3)).reshape(-1, 3, 3), tilt.apply(Z)
    base = occupancy_area(tris, normal=normal).area_m2
    rot = Rotation.from_rotvec(rotvec)
    moved = rot.apply(tris.reshape(-1, 3)).reshape(-1, 3, 3) + shift
    assert occupancy_area(moved, normal=rot.apply(normal)).area_m2 == pytest.approx(base, rel=0.01)
    # the sign of the normal does not matter
    assert occupancy_area(moved, normal=-rot.apply(normal)).area_m2 == pytest.approx(base, rel=0.01)


def _reference_grid(local: np.ndarray, height: int, width: int) -> np.ndarray:
    """The scanline rule in numpy, all (triangle, row) spans at once (the vectorised code
    ``occupancy_area`` ran before its compiled pass)."""
    ymin, ymax = local[..., 1].min(axis=1), local[..., 1].max(axis=1)
    j0 = np.maximum(np.ceil(ymin), 0).astype(np.int64)
    j1 = np.minimum(np.floor(ymax), height - 1).astype(np.int64)
    nrows = np.maximum(j1 - j0 + 1, 0)
    tri = np.repeat(np.arange(len(local)), nrows)
    rows = j0[tri] + (np.arange(tri.size) - np.repeat(np.cumsum(nrows) - nrows, nrows))
    p, q = local[tri], np.roll(local[tri], -1, axis=1)
    y = rows.astype(np.float64)[:, None]
    valid = (y >= np.minimum(p[..., 1], q[..., 1])) & (y <= np.maximum(p[..., 1], q[..., 1])) & (q[..., 1] != p[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = p[..., 0] + (y - p[..., 1]) / (q[..., 1] - p[..., 1]) * (q[..., 0] - p[..., 0])
    i0 = np.maximum(np.ceil(np.where(valid, x, np.inf).min(axis=1)), 0)
    i1 = np.minimum(np.floor(np.where(valid, x, -np.inf).max(axis=1)), width - 1)
    grid = np.zeros((height, width), dtype=bool)
    for r, a, b in zip(rows[i1 >= i0], i0[i1 >= i0].astype(int), i1[i1 >= i0].astype(int)):
        grid[r, a : b + 1] = True
    return grid


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_scanline_marks_the_cells_of_the_numpy_rule(seed):
    """Triangles in cell-centre index space, some with vertices on cell centres, horizontal
    edges, slivers and parts outside the grid: the same cells, exactly."""
    from laiflow.geometry.area.projected import rasterise

    rng = np.random.default_rng(seed)
    height, width = 37, 53
    # triangles a few cells across, as leaf lattices are, some reaching out of the grid
    local = rng.uniform(-4, [57, 41], (300, 1, 2)) + rng.uniform(-3, 3, (300, 3, 2))
    local[:60] = np.round(local[:60])  # vertices on cell centres: edges through them
    local[60:120, 1, 1] = local[60:120, 0, 1]  # a horizontal edge
    local[120:160, 2] = local[120:160, 0] + 1e-9 * rng.standard_normal((40, 2))  # slivers
    expected = _reference_grid(local, height, width)
    grid = np.zeros((height, width), dtype=bool)
    rasterise(np.ascontiguousarray(local), grid)
    assert np.array_equal(grid, expected)
    assert 0.2 < grid.mean() < 0.95


def test_leaves_metres_apart_on_one_grid_cover_what_each_covers_alone():
    """A field's grid is mostly empty (its empty bands are skipped): the same union as apart."""
    rng = np.random.default_rng(1)
    tri = rng.uniform(0, 0.05, (400, 3, 3))
    far = tri + np.array([12.0, 9.0, 0.0])
    one = occupancy_area(tri, normal=[0, 0, 1]).area_m2
    both = occupancy_area(np.concatenate([tri, far]), normal=[0, 0, 1]).area_m2
    assert both == pytest.approx(2 * one, rel=1e-3)
