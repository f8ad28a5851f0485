"""Working on fewer points: budget thinning, carried-back labels, and the fast graph paths.

The skeleton and the plant graph of a dense cloud run on a voxel-thinned subset;
these tests check the thinning itself, that every input row still gets a label,
that the thinned answers match the full ones on shapes with known answers, and
that the shortcuts of the graph module (leaf-order queries, searches without
transposes) give exactly the answers of the plain calls.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import sparse
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from laiflow.evaluate import match_instances
from laiflow.geometry._core.graph import geodesic_from, graph_components, neighbourhood_graph, pair_components
from laiflow.geometry._core.thinning import GRAPH_POINTS, nearest_kept, thin_to_budget
from laiflow.geometry.plants.stems import assign_plants, find_stems
from laiflow.geometry.segment.leaves import segment_leaves
from laiflow.geometry.skeleton.level_sets import ENDPOINT, INTERSECTION, build_skeleton
from laiflow.testing.shapes import UP, plant, straight_strip


def surface(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points on a wavy 1 m x 0.5 m sheet (metres)."""
    xy = rng.uniform(0, 1, (n, 2)) * [1.0, 0.5]
    return np.c_[xy, 0.05 * np.sin(6 * xy[:, 0]) * np.cos(4 * xy[:, 1])]


# ---------------------------------------------------------------- thinning


@pytest.mark.parametrize("seed, n, budget", [(0, 20000, 5000), (1, 20000, 19999), (2, 5000, 300), (3, 30000, 29)])
def test_thinning_keeps_at_most_the_budget_and_labels_every_row(seed, n, budget):
    rng = np.random.default_rng(seed)
    p = surface(rng, n)
    sp = float(np.median(cKDTree(p).query(p, k=2)[0][:, 1]))
    th = thin_to_budget(p, max_points=budget, spacing=sp)
    assert th.thinned and len(th.keep) <= budget
    assert len(th.keep) >= 0.6 * budget  # the voxel is not much larger than needed
    assert np.all(np.diff(th.keep) > 0)
    assert th.nearest.shape == (n,) and th.nearest.min() >= 0 and th.nearest.max() < len(th.keep)
    np.testing.assert_array_equal(th.nearest[th.keep], np.arange(len(th.keep)))
    # nearest really is the nearest kept point, and no farther than a voxel diagonal
    d_true, _ = cKDTree(p[th.keep]).query(p)
    d_got = np.linalg.norm(p - p[th.keep][th.nearest], axis=1)
    np.testing.assert_allclose(d_got, d_true, atol=1e-12)
    assert d_got.max() <= np.sqrt(3) * th.voxel_size + 1e-12


def test_thinning_within_budget_is_the_identity():
    p = surface(np.random.default_rng(4), 1000)
    for budget in (None, 1000, 5000):
        th = thin_to_budget(p, max_points=budget, spacing=0.01)
        assert not th.thinned and th.voxel_size == 0.0
        np.testing.assert_array_equal(th.keep, np.arange(1000))
        np.testing.assert_array_equal(th.nearest, np.arange(1000))
    with pytest.raises(ValueError, match="max_points"):
        thin_to_budget(p, max_points=0, spacing=0.01)
    with pytest.raises(ValueError, match="spacing"):
        thin_to_budget(p, max_points=10, spacing=0.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shift=st.floats(-1e3, 1e3), budget=st.integers(50, 2000))
def test_thinning_is_deterministic_and_moves_with_the_cloud(seed, shift, budget):
    rng = np.random.default_rng(seed)
    p = surface(rng, 4000)  # random points: no exact ties for rounding to break differently
    a = thin_to_budget(p, max_points=budget, spacing=1 / 256)
    b = thin_to_budget(p, max_points=budget, spacing=1 / 256)
    np.testing.assert_array_equal(a.keep, b.keep)
    np.testing.assert_array_equal(a.nearest, b.nearest)
    c = thin_to_budget(p + [shift, -shift, 0.5 * shift], max_points=budget, spacing=1 / 256)
    np.testing.assert_array_equal(a.keep, c.keep)


def test_nearest_kept_ignores_the_query_order():
    rng = np.random.default_rng(5)
    p = surface(rng, 3000)
    keep = np.sort(rng.choice(3000, 300, replace=False))
    a = nearest_kept(p, keep)
    b = nearest_kept(p, keep, order=rng.permutation(3000))
    d = np.linalg.norm(p - p[keep][a], axis=1)
    np.testing.assert_allclose(np.linalg.norm(p - p[keep][b], axis=1), d, atol=1e-12)


# ---------------------------------------------------------------- graph shortcuts


@pytest.mark.parametrize("seed, n, radius, k", [(0, 3000, 0.03, 12), (1, 12000, 0.015, 8), (2, 500, 0.2, 4)])
def test_graph_shortcuts_equal_the_plain_calls(seed, n, radius, k):
    rng = np.random.default_rng(seed)
    p = np.vstack([surface(rng, n), surface(rng, n // 10) + [0, 0, 0.3]])
    g = neighbourhood_graph(p, radius=radius, k=k)
    assert (abs(g - g.T) > 0).nnz == 0  # symmetric
    # the same edges as the textbook construction: each point to its k nearest within radius
    d, i = cKDTree(p).query(p, k=k + 1, distance_upper_bound=radius)
    ok = np.isfinite(d[:, 1:])
    ref = set(zip(np.repeat(np.arange(len(p)), k)[ok.ravel()].tolist(), i[:, 1:][ok].tolist()))
    ref |= {(b, a) for a, b in ref}
    coo = g.tocoo()
    assert set(zip(coo.row.tolist(), coo.col.tolist())) == ref
    count, lab = graph_components(g, symmetric=True)
    count0, lab0 = connected_components(g, directed=False)
    assert count == count0
    np.testing.assert_array_equal(lab, lab0)
    src = rng.choice(len(p), 3, replace=False)
    dist, near = geodesic_from(g, src, symmetric=True)
    dist0, _near0 = geodesic_from(g, src)
    np.testing.assert_allclose(dist, dist0, rtol=1e-12)
    np.testing.assert_array_equal(near[np.isfinite(dist)] >= 0, True)
    np.testing.assert_allclose(dist, dijkstra(g, directed=False, indices=src).min(axis=0), rtol=1e-12)


@pytest.mark.parametrize("seed, n, link", [(0, 1, 0.1), (1, 2000, 0.01), (2, 2000, 0.03), (3, 300, 0.2)])
def test_pair_components_are_the_labels_of_the_pairs_matrix(seed, n, link):
    # find_stems' slab sections: the components of a KD-tree's pairs, numbered by their lowest point
    xy = np.random.default_rng(seed).random((n, 2))
    pairs = cKDTree(xy).query_pairs(link, output_type="ndarray")
    count, lab = pair_components(n, pairs)
    count0, lab0 = connected_components(sparse.coo_matrix((np.ones(len(pairs)), pairs.T), shape=(n, n)), directed=False)
    assert count == count0 and lab.dtype == lab0.dtype
    np.testing.assert_array_equal(lab, lab0)


# ---------------------------------------------------------------- skeleton on a budget


@pytest.mark.parametrize("seed", [0, 1])
def test_thinned_strip_skeleton_keeps_its_topology_and_labels_every_point(seed):
    sp = 0.002
    p = straight_strip(seed, sp)
    root = [[0.0, 0.0, 0.2]]
    full = build_skeleton(p, up=UP, offset=0.0, spacing=sp, roots=root)
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=sp, roots=root, max_points=len(p) // 5)
    assert sk.point_node.shape == (len(p),) and sk.point_geodesic.shape == (len(p),)
    assert set(np.unique(sk.point_node)) == set(range(sk.n_nodes))
    assert (sk.kind == INTERSECTION).sum() == 0 and (sk.kind == ENDPOINT).sum() == 2
    ends = np.sort(sk.nodes[sk.kind == ENDPOINT][:, 0])
    assert ends[0] == pytest.approx(sk.nodes[sk.root_nodes[0]][0]) and ends[0] < sk.bin_width
    assert ends[1] == pytest.approx(p[:, 0].max(), abs=4 * sp)  # the tip node reaches the far end
    # geodesic distance along the strip is the same measured on the full or the thinned points
    assert sk.point_geodesic.max() == pytest.approx(full.point_geodesic.max(), rel=0.03)
    # (within 0.6 bins: the root patch, half a bin around the root, grows with the bin)
    assert np.abs(sk.point_geodesic - full.point_geodesic).max() < 0.6 * sk.bin_width
    assert np.corrcoef(sk.point_geodesic, full.point_geodesic)[0, 1] > 0.9995
    # the thinned points sample the surface ~sqrt(5) x coarser: the default level sets are wider
    assert 1.5 < sk.bin_width / full.bin_width < 3.0


def test_thinned_skeleton_roots_are_input_rows():
    sp = 0.002
    a = straight_strip(0, sp)
    b = straight_strip(1, sp) + [0.0, 0.5, 0.0]
    p = np.concatenate([a, b])
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=sp, roots=[[0.4, 0.0, 0.2]], max_points=len(p) // 4)
    assert len(sk.root_points) == 2
    assert np.linalg.norm(p[sk.root_points[0]] - [0.4, 0.0, 0.2]) < 0.02
    assert set(sk.node_root[sk.point_node[: len(a)]]) == {0}
    assert set(sk.node_root[sk.point_node[len(a) :]]) == {1}


@pytest.mark.parametrize("seed", [0, 1])
def test_plant_segmented_on_a_budget_matches_the_truth(seed):
    # a 4 mm plant thinned to a quarter of its points is still cut into its leaves
    sp = 0.004
    p, t = plant(seed, spacing=sp)
    stems = find_stems(p, up=UP, offset=0.0, spacing=sp)
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=sp, roots=[s.foot for s in stems], max_points=len(p) // 4)
    seg = segment_leaves(p, sk, up=UP, offset=0.0, spacing=sp)
    sc = match_instances(seg.leaf, t)
    assert sc.recall >= 0.8 and sc.precision >= 0.8


@pytest.mark.parametrize("seed", [0, 1])
def test_plants_assigned_on_a_budget_as_on_every_point(seed):
    sp = 0.005
    parts, plants = [], []
    for i, x in enumerate((0.0, 0.3)):
        q, _ = plant(seed * 10 + i, base=(x, 0.0), spacing=sp)
        parts.append(q)
        plants.append(np.full(len(q), i))
    p, truth = np.concatenate(parts), np.concatenate(plants)
    stems = find_stems(p, up=UP, offset=0.0, spacing=sp)
    assert len(stems) == 2
    leaf = np.full(len(p), -1)  # no leaves: every point goes to its geodesically nearest base
    full = assign_plants(p, leaf, stems, spacing=sp)
    thin = assign_plants(p, leaf, stems, spacing=sp, max_points=len(p) // 6)
    assert thin.shape == (len(p),) and thin.min() >= 0
    assert (thin == full).mean() > 0.98
    order = np.argsort([s.base[0] for s in stems])
    assert (order[truth] == thin).mean() > 0.9


def test_stage_budgets_are_the_shared_default():
    from laiflow.stages.plants import Stems
    from laiflow.stages.segment import LevelSetSkeleton

    assert LevelSetSkeleton.Params().max_points == GRAPH_POINTS
    assert Stems.Params().max_points == GRAPH_POINTS


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), n_leaves=st.integers(1, 12), n_plants=st.integers(1, 5))
def test_leaf_owners_is_the_per_leaf_majority(seed, n, n_leaves, n_plants):
    from laiflow.geometry.plants.owners import leaf_owners

    rng = np.random.default_rng(seed)
    leaf = rng.integers(-1, n_leaves, n)
    plant = rng.integers(-1, n_plants, n)
    got = leaf_owners(leaf, plant)
    for lf in range(n_leaves):
        sel = plant[leaf == lf]
        sel = sel[sel >= 0]
        if len(sel):
            assert got[lf] == int(np.bincount(sel).argmax())  # argmax: ties to the lower plant
        else:
            assert lf not in got
