"""The leaf-order neighbour helpers give exactly what plain cKDTree queries give."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from laiflow.geometry._core.spacing import count_own_neighbors, query_own_points, tree_rank


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_query_own_points_equals_plain_query(seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(3000, 3))
    pts = np.vstack([pts, pts[:200]])  # duplicates
    tree = cKDTree(pts)
    d, i = query_own_points(tree, k=8)
    d0, i0 = tree.query(pts, k=8)
    np.testing.assert_array_equal(d, d0)
    # Indices may differ only between exactly tied neighbours.
    np.testing.assert_array_equal(np.linalg.norm(pts[i] - pts[:, None, :], axis=2), d0)


def test_tree_rank_is_a_permutation():
    pts = np.random.default_rng(3).uniform(size=(1000, 3))
    r = tree_rank(cKDTree(pts))
    assert sorted(r.tolist()) == list(range(1000))


@pytest.mark.parametrize("r", [0.05, 0.1, 0.2])
def test_count_own_neighbors_equals_ball_counts(r):
    pts = np.random.default_rng(4).uniform(size=(2000, 3))
    tree = cKDTree(pts)
    np.testing.assert_array_equal(count_own_neighbors(tree, r=r), tree.query_ball_point(pts, r, return_length=True))
