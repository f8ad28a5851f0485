"""The compiled Delaunay triangulation gives qhull's triangles, or hands over to qhull."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from laiflow.geometry._core.delaunay2d import delaunay


def _triples(simp: np.ndarray) -> np.ndarray:
    key = np.sort(simp, axis=1)
    return key[np.lexsort(key.T[::-1])]


def _check_neighbours(simp: np.ndarray, nb: np.ndarray) -> None:
    for t in range(len(simp)):
        for k in range(3):
            o = nb[t, k]
            if o >= 0:
                edge = {simp[t, (k + 1) % 3], simp[t, (k + 2) % 3]}
                assert edge <= set(simp[o]) and simp[t, k] not in set(simp[o])
                assert t in nb[o]


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 600), st.sampled_from(["square", "strip", "disc", "clustered"]))
def test_the_triangles_are_qhulls(seed, n, shape):
    gen = np.random.default_rng(seed)
    pts = gen.random((n, 2))
    if shape == "strip":
        pts *= [0.6, 0.03]
    elif shape == "disc":
        r, a = np.sqrt(pts[:, 0]) * 0.1, 2 * np.pi * pts[:, 1]
        pts = np.c_[r * np.cos(a), r * np.sin(a)]
    elif shape == "clustered":
        pts[: n // 2] = 0.5 + 1e-4 * gen.normal(size=(n // 2, 2))
    out = delaunay(pts)
    if out is None:  # a test too close to call: qhull decides
        return
    simp, nb = out
    ref = Delaunay(pts)
    ours, theirs = _triples(simp), _triples(ref.simplices)
    assert len(ours) == len(theirs)
    if not np.array_equal(ours, theirs):
        # qhull decides near-cocircular quadruples in floating point (a cluster of 1e-4 noise at
        # 0.5, seed 9345, n 510: two of its triangles hold a point in their circumcircle): where
        # the two differ, ours must be the Delaunay triangles in exact arithmetic
        differ = {tuple(t) for t in ours} - {tuple(t) for t in theirs}
        assert len(differ) <= 0.01 * len(ours) + 2
        assert all(_empty_circle(pts, t) for t in differ)
    assert (nb < 0).sum() == (ref.neighbors < 0).sum()
    _check_neighbours(simp, nb)


def _empty_circle(pts: np.ndarray, tri: tuple[int, int, int]) -> bool:
    """No point strictly inside the circumcircle of ``tri``, in exact rational arithmetic."""
    from fractions import Fraction

    a, b, c = ([Fraction(float(v)) for v in pts[i]] for i in tri)
    if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) < 0:
        b, c = c, b
    centre = pts[list(tri)].mean(axis=0)
    near = np.argsort(np.linalg.norm(pts - centre, axis=1))[:60]  # any point inside is among the nearest
    for i in near:
        if i in tri:
            continue
        d = [Fraction(float(v)) for v in pts[i]]
        rows = [(p[0] - d[0], p[1] - d[1]) for p in (a, b, c)]
        lift = [x * x + y * y for x, y in rows]
        det = (
            rows[0][0] * (rows[1][1] * lift[2] - lift[1] * rows[2][1])
            - rows[0][1] * (rows[1][0] * lift[2] - lift[1] * rows[2][0])
            + lift[0] * (rows[1][0] * rows[2][1] - rows[1][1] * rows[2][0])
        )
        if det > 0:
            return False
    return True


def test_where_qhull_is_not_delaunay_ours_is():
    gen = np.random.default_rng(9345)
    n = 510
    pts = gen.random((n, 2))
    pts[: n // 2] = 0.5 + 1e-4 * gen.normal(size=(n // 2, 2))
    simp, _ = delaunay(pts)
    ours = {tuple(t) for t in _triples(simp)}
    theirs = {tuple(t) for t in _triples(Delaunay(pts).simplices)}
    assert ours != theirs
    assert all(_empty_circle(pts, t) for t in ours - theirs)
    assert not all(_empty_circle(pts, t) for t in theirs - ours)


def test_degenerate_sets_are_left_to_qhull():
    gen = np.random.default_rng(0)
    pts = gen.random((50, 2))
    assert delaunay(np.r_[pts, pts[:1]]) is None  # a duplicated point
    assert delaunay(np.c_[np.arange(10.0), 2 * np.arange(10.0)]) is None  # all on a line
    g = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(-1, 2)
    assert delaunay(g) is None  # cocircular squares
    assert delaunay(pts[:2]) is None and delaunay(np.full((5, 2), np.nan)) is None


@pytest.mark.parametrize("n", [3, 4, 1000])
def test_small_and_large_sets(n):
    pts = np.random.default_rng(n).random((n, 2))
    simp, nb = delaunay(pts)
    ref = Delaunay(pts)
    assert np.array_equal(_triples(simp), _triples(ref.simplices))
    _check_neighbours(simp, nb)
