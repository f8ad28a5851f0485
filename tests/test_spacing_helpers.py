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
    d0, _i0 = tree.query(pts, k=8)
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


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((4, 2)), r"must be an \(N, 3\) array, got shape \(4, 2\); pass x, y, z columns"),
        (np.full((4, 3), np.nan), "contains NaN or Inf coordinates; drop those rows first"),
    ],
)
def test_one_points_check_for_every_geometry_function(points, match):
    """Segmentation and spacing checked points with two as_points raising different errors: the one
    check raises an InputError (one line at the CLI) that is also a ValueError (numpy-style callers)."""
    from laiflow.errors import InputError
    from laiflow.geometry._core.checks import as_points
    from laiflow.geometry._core.spacing import point_spacing
    from laiflow.geometry.skeleton.level_sets import build_skeleton

    for call in (
        lambda: as_points(points),
        lambda: point_spacing(points),
        lambda: build_skeleton(points, up=[0, 0, 1], offset=0.0, spacing=0.01),
    ):
        with pytest.raises(InputError, match=match) as exc:
            call()
        assert isinstance(exc.value, ValueError)
        assert "\n" not in str(exc.value)
