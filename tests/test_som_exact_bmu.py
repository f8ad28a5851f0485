"""The compiled exact best-matching-unit search of the batch SOM gives the nearest node, and the
paper's SOM (``area.som``) trained with it is the SOM trained with a KD-tree per epoch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from laiflow.geometry.area.batch_som import batch_som, exact_bmu, pca_grid
from laiflow.geometry.area.kohonen import kohonen_area


@pytest.fixture(scope="module")
def per_leaf(benchmark_module):
    return benchmark_module("per_leaf")


def _brute(points: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Nearest node of every point by comparing all (the lowest index on a tie, as argmin)."""
    d = ((points[:, None, :] - nodes[None, :, :]) ** 2).sum(-1)
    return np.argmin(d, axis=1)


def _strip(n: int = 2500, seed: int = 0, bend: float = 0.0) -> np.ndarray:
    u = np.random.default_rng(seed).random((n, 2)) * [0.5, 0.08]
    return np.c_[u, bend * u[:, 0] ** 2]


@pytest.mark.parametrize("shape", [(2, 2), (5, 3), (9, 6), (40, 7), (13, 13)])
def test_exact_search_is_the_nearest_node_from_any_guess(shape: tuple[int, int]) -> None:
    gen = np.random.default_rng(sum(shape))
    r, c = shape
    pts = gen.normal(size=(3000, 3)) * [1.0, 0.5, 0.1]
    lattices = {
        "flat grid": pca_grid(pts, shape),
        "random nodes": gen.normal(size=(r, c, 3)),
        "folded": pca_grid(pts, shape)[:, ::-1][gen.permutation(r)],
    }
    for name, w in lattices.items():
        nodes = np.ascontiguousarray(w.reshape(-1, 3))
        want = _brute(pts, nodes)
        # the distance is the KD-tree's least distance (the tree may pick another of tied nodes)
        dist, _ = cKDTree(nodes).query(pts)
        for guess in (None, np.zeros(len(pts), np.int64), gen.integers(0, r * c, len(pts))):
            got = np.zeros(len(pts), np.int64) if guess is None else guess.copy()
            exact_bmu(pts, nodes, r, c, got, guess is not None)
            assert np.array_equal(got, want), name
            assert np.allclose(np.linalg.norm(pts - nodes[got], axis=1), dist, rtol=0, atol=1e-12), name


def test_exact_search_takes_the_lowest_of_tied_nodes() -> None:
    # duplicated nodes and points at the same distance from two nodes: ties everywhere
    x, y = np.meshgrid(np.arange(6.0), np.arange(4.0), indexing="ij")
    w = np.stack([np.floor(x / 2), y, np.zeros_like(x)], axis=-1)  # rows 0-1, 2-3, 4-5 coincide
    pts = np.c_[np.repeat(np.arange(0.0, 3.0, 0.5), 8), np.tile(np.arange(0.0, 4.0, 0.5), 6), np.zeros(48)]
    nodes = np.ascontiguousarray(w.reshape(-1, 3))
    for guess in (False, True):
        got = np.full(len(pts), 23, np.int64)
        exact_bmu(pts, nodes, 6, 4, got, guess)
        assert np.array_equal(got, _brute(pts, nodes))


def test_batch_training_is_the_kd_tree_training(per_leaf) -> None:
    gen = np.random.default_rng(4)
    for pts, shape in ((_strip(bend=0.4), (40, 7)), (gen.normal(size=(1500, 3)), (11, 6))):
        w0 = pca_grid(pts, shape)
        w, bmu = batch_som(pts, w0, iterations=20, sigma=(max(shape) / 2, 0.5))
        ref_w, ref_bmu = per_leaf.reference_batch_som(pts, w0, iterations=20, sigma=(max(shape) / 2, 0.5))
        assert np.array_equal(bmu, ref_bmu)
        np.testing.assert_allclose(w, ref_w, rtol=1e-12, atol=0)


@pytest.mark.parametrize(
    ("n", "seed", "bend", "kw", "area", "total"),
    [
        # kohonen_area(_strip(n, seed, bend), rng=5, **kw) at 37bd063, before the compiled search:
        # the area and the sum of the lattice's coordinates
        (2500, 0, 0.4, {}, 0.031280490111402805, 90.33801383262912),
        (2500, 0, 0.4, {"border": True}, 0.039843440772321964, 90.39337169512045),
        (2500, 0, 0.4, {"init": "random", "rows": 12, "cols": 5}, 0.024451543461186352, 19.239539281171325),
        (6000, 1, 0.0, {}, 0.030666858605692036, 81.21341137191592),
        (3000, 2, 1.0, {"border": True}, 0.044163690768151465, 106.52633304266175),
        (3000, 2, 1.0, {"init": "random", "rows": 12, "cols": 5}, 0.026964186664775177, 22.737883281570788),
    ],
)
def test_paper_som_area_is_the_one_stored_before_the_change(n, seed, bend, kw, area, total, per_leaf) -> None:
    pts = _strip(n, seed, bend)
    res = kohonen_area(pts, rng=5, **kw)
    assert res.area_m2 == pytest.approx(area, rel=1e-9, abs=0)
    assert float(res.lattice.sum()) == pytest.approx(total, rel=1e-9, abs=0)
    with per_leaf.reference_training():
        ref = kohonen_area(pts, rng=5, **kw)
    assert res.area_m2 == pytest.approx(ref.area_m2, rel=1e-9, abs=0)
