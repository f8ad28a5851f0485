"""The compiled Delaunay triangulation gives qhull's triangles, or hands over to qhull."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from laiflow.geometry.delaunay2d import delaunay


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
    assert np.array_equal(_triples(simp), _triples(ref.simplices))
    assert (nb < 0).sum() == (ref.neighbors < 0).sum()
    _check_neighbours(simp, nb)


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
