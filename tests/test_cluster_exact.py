"""Euclidean clusters stay exact where the cheap first pass cannot see a link."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import laiflow.geometry.filters.clusters as cluster
from laiflow.geometry.filters.clusters import euclidean_clusters
from laiflow.testing.shapes import same_partition


def brute_partition(pts: np.ndarray, tol: float) -> np.ndarray:
    """Components of the full radius graph (every pair closer than tol, closed)."""
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
    n = len(pts)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def sheet(rng: np.random.Generator, z: float, step: float, side: float = 1.0) -> np.ndarray:
    g = np.arange(0.0, side, step)
    xx, yy = np.meshgrid(g, g)
    p = np.c_[xx.ravel(), yy.ravel(), np.full(xx.size, z)]
    return p + rng.normal(0.0, 0.05 * step, p.shape) * [1, 1, 0]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("gap_over_tol, n_clusters", [(0.97, 1), (1.03, 2)])
def test_dense_parallel_sheets_join_only_within_the_tolerance(seed, gap_over_tol, n_clusters):
    # Each point's 8 nearest neighbours lie in its own dense sheet, so only the
    # second (exact) pass can see the links across the gap.
    rng = np.random.default_rng(seed)
    step, tol = 0.01, 0.05
    pts = np.vstack([sheet(rng, 0.0, step), sheet(rng, gap_over_tol * tol, step)])
    pts = pts[rng.permutation(len(pts))]
    lab = euclidean_clusters(pts, tolerance=tol)
    assert len(np.unique(lab)) == n_clusters
    assert same_partition(lab, brute_partition(pts, tol))


def test_first_pass_pieces_are_rejoined(monkeypatch):
    # With one neighbour per cell the first pass leaves many pieces; the second
    # pass alone must rebuild the clusters of the full radius graph.
    monkeypatch.setattr(cluster, "REP_NEIGHBOURS", 1)
    rng = np.random.default_rng(5)
    tol = 0.05
    slab = np.vstack([sheet(rng, z, 0.01, side=0.2) for z in np.arange(0.0, 0.06, 0.01)])
    pts = np.vstack([slab, slab + [0.0, 0.0, 0.05 + 0.97 * tol], slab + [0.0, 0.0, 0.5]])
    cell, m = cluster.voxel_index(pts, voxel_size=tol / np.sqrt(3.0) * (1.0 - 1e-9))
    assert len(np.unique(cluster.cell_pieces(pts, cell, m, tol))) > 3
    lab = euclidean_clusters(pts, tolerance=tol)
    assert len(np.unique(lab)) == 2
    assert same_partition(lab, brute_partition(pts, tol))


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_clumps=st.integers(1, 6),
    tol=st.floats(0.02, 0.2),
    slab=st.sampled_from([1 << 18, 50, 7]),
    reps=st.sampled_from([1, 8]),
)
def test_matches_the_full_radius_graph_on_mixed_densities(seed, n_clumps, tol, slab, reps):
    # dense clumps, sparse scatter and thin bridges: every pass has something to do
    rng = np.random.default_rng(seed)
    parts = [
        c + rng.normal(0, rng.uniform(0.005, 0.05), (int(rng.integers(20, 300)), 3))
        for c in rng.uniform(0, 1, (n_clumps, 3))
    ]
    a, b = rng.uniform(0, 1, (2, 3))
    parts.append(a + np.linspace(0, 1, 40)[:, None] * (b - a))
    parts.append(rng.uniform(0, 1, (int(rng.integers(0, 200)), 3)))
    pts = np.vstack(parts)
    old = cluster.SLAB_POINTS, cluster.REP_NEIGHBOURS
    cluster.SLAB_POINTS, cluster.REP_NEIGHBOURS = slab, reps
    try:
        lab = euclidean_clusters(pts, tolerance=tol)
    finally:
        cluster.SLAB_POINTS, cluster.REP_NEIGHBOURS = old
    assert same_partition(lab, brute_partition(pts, tol))
    sizes = np.bincount(lab)
    assert np.all(np.diff(sizes) <= 0)


def test_labels_do_not_depend_on_the_row_order():
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.normal(c, 0.03, (200, 3)) for c in rng.uniform(0, 1, (5, 3))])
    lab = euclidean_clusters(pts, tolerance=0.04)
    perm = rng.permutation(len(pts))
    assert same_partition(euclidean_clusters(pts[perm], tolerance=0.04), lab[perm])
