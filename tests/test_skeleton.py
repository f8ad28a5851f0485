"""Geodesic level-set skeleton: topology, tips, roots, invariances."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.errors import InputError, UsageError
from laiflow.geometry.skeleton.level_sets import ENDPOINT, INTERSECTION, build_skeleton, distinct_rows, surface_sampling
from laiflow.testing.shapes import UP, ribbon, straight_strip


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_straight_strip_is_one_path_whose_tips_reach_the_ends(seed):
    sp = 0.005
    p = straight_strip(seed, sp)
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=sp)
    assert (sk.kind == INTERSECTION).sum() == 0
    ends = sk.nodes[sk.kind == ENDPOINT]
    assert len(ends) == 2
    assert np.sort(ends[:, 0]) == pytest.approx([p[:, 0].min(), p[:, 0].max()], abs=2 * sp)
    assert sk.point_node.shape == (len(p),)
    assert set(np.unique(sk.point_node)) == set(range(sk.n_nodes))
    # level sets are bin_width apart along a strip
    assert sk.node_spacing == pytest.approx(sk.bin_width, rel=0.25)


def test_kind_follows_degree_on_a_y():
    sp = 0.005
    t = np.linspace(0, 1, 60)[:, None]
    stemline = np.array([0, 0, 0.0]) + t * np.array([0, 0, 0.3])
    arm1 = np.array([0, 0, 0.3]) + t * np.array([0.25, 0, 0.15])
    arm2 = np.array([0, 0, 0.3]) + t * np.array([-0.25, 0, 0.15])
    p = np.concatenate([ribbon(c, [0, 1, 0], 0.04, sp, i, taper=False) for i, c in enumerate([stemline, arm1, arm2])])
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=sp)
    deg = sk.degree
    assert np.array_equal(sk.kind == ENDPOINT, deg <= 1)
    assert np.array_equal(sk.kind == INTERSECTION, deg >= 3)
    assert (sk.kind == ENDPOINT).sum() == 3
    assert (sk.kind == INTERSECTION).sum() >= 1
    ends = sk.nodes[sk.kind == ENDPOINT]
    ends = ends[np.argsort(ends[:, 0])]
    assert ends[:, 0] == pytest.approx([-0.25, 0.0, 0.25], abs=3 * sp)
    assert ends[:, 2] == pytest.approx([0.45, 0.0, 0.45], abs=3 * sp)


def test_disconnected_parts_each_get_a_root_and_roots_are_respected():
    sp = 0.005
    a = straight_strip(0, sp)
    b = straight_strip(1, sp) + [0.0, 0.5, 0.0]
    p = np.concatenate([a, b])
    sk = build_skeleton(p, up=UP, offset=0.0, spacing=sp, roots=[[0.4, 0.0, 0.2]])
    assert len(sk.root_nodes) == 2
    assert sk.nodes[sk.root_nodes[0]][0] > 0.35  # the given root, at the far end
    assert set(sk.node_root[sk.point_node[: len(a)]]) == {0}
    assert set(sk.node_root[sk.point_node[len(a) :]]) == {1}
    assert sk.point_geodesic[: len(a)].max() == pytest.approx(0.4, abs=0.03)


def test_duplicated_points_give_the_same_skeleton():
    # node sizes decide which small level-set pieces merge: a point given three times
    # must count once (it changed a sparse plant's leaf areas by up to 10 %)
    sp = 0.005
    t = np.linspace(0, 1, 60)[:, None]
    stemline = t * np.array([0, 0, 0.3])
    arm = np.array([0, 0, 0.3]) + t * np.array([0.25, 0, 0.15])
    p = np.concatenate([ribbon(c, [0, 1, 0], 0.04, sp, i) for i, c in enumerate([stemline, arm])])
    rows = np.random.default_rng(0).permutation(np.repeat(np.arange(len(p)), 3))
    sk1 = build_skeleton(p, up=UP, offset=0.0, spacing=sp)
    sk3 = build_skeleton(p[rows], up=UP, offset=0.0, spacing=sp)
    assert sk3.n_nodes == sk1.n_nodes
    assert np.allclose(np.sort(sk3.nodes, axis=0), np.sort(sk1.nodes, axis=0))
    assert sk3.point_node.shape == (len(rows),)
    # copies of a location share its node
    order = np.argsort(rows, kind="stable")
    assert (sk3.point_node[order].reshape(-1, 3) == sk3.point_node[order][::3, None]).all()


def test_distinct_rows_groups_copies_and_signed_zeros():
    p = np.array([[0.0, 1, 2], [1, 1, 1], [-0.0, 1, 2], [1, 1, 1], [2, 2, 2]])
    first, inverse = distinct_rows(p)
    assert len(first) == 3
    assert np.array_equal(p[first][inverse] + 0.0, p + 0.0)
    assert inverse[0] == inverse[2] and inverse[1] == inverse[3] != inverse[4]
    assert distinct_rows(np.random.default_rng(1).random((50, 3))) == (None, None)


@pytest.mark.parametrize("scale", [0.001, 1.0, 250.0])
def test_skeleton_scales_with_the_points(scale):
    sp = 0.005
    p = straight_strip(3, sp)
    sk1 = build_skeleton(p, up=UP, offset=0.0, spacing=sp)
    sk2 = build_skeleton(p * scale, up=UP, offset=0.0, spacing=sp * scale)
    assert sk2.n_nodes == sk1.n_nodes
    assert np.allclose(np.sort(sk2.nodes, axis=0), np.sort(sk1.nodes, axis=0) * scale, rtol=1e-6, atol=1e-9 * scale)


def test_surface_sampling_is_the_spacing_on_even_surfaces_and_larger_on_clumps():
    sp = 0.005
    p = straight_strip(0, sp)
    assert surface_sampling(p, sp) == pytest.approx(sp, rel=0.2)
    clumped = np.concatenate([p, p + 0.1 * sp])  # every point seen twice
    assert surface_sampling(clumped, 0.1 * sp) > 5 * 0.1 * sp


def test_bad_inputs_raise_laiflow_errors():
    with pytest.raises(InputError):
        build_skeleton(np.zeros((5, 2)), up=UP, offset=0.0, spacing=0.01)
    with pytest.raises(InputError):
        build_skeleton(np.zeros((0, 3)), up=UP, offset=0.0, spacing=0.01)
    with pytest.raises(UsageError):
        build_skeleton(np.zeros((5, 3)), up=UP, offset=0.0, spacing=0.0)
    with pytest.raises(UsageError):
        build_skeleton(np.zeros((5, 3)), up=[0, 0, 0], offset=0.0, spacing=0.01)


def _t_junction(height: float, step: float = 0.01) -> np.ndarray:
    """A flat sheet on z = 0 (x 0..0.8) with an upright sheet standing on it at x = 0.5 (up to ``height``)."""
    g = np.arange(0.0, 0.1 + 1e-9, step)
    flat = np.array([(x, y, 0.0) for x in np.arange(0.0, 0.8 + 1e-9, step) for y in g])
    wall = np.array([(0.5, y, z) for z in np.arange(step, height + 1e-9, step) for y in g])
    return np.vstack([flat, wall])


def _root_of_points(sk) -> np.ndarray:
    return sk.node_root[sk.point_node]


@pytest.mark.parametrize("height", [0.48, 0.49])
def test_a_sheet_running_on_past_another_plant_stays_with_its_own_root(height):
    """One plant's leaf (the flat sheet, rooted at x = 0) runs on past where another plant (the
    upright sheet, rooted at its top) stands on it. Plain geodesics hand the far part of the
    flat sheet to the upright sheet's root, which reaches it a little sooner; stretched across
    the bend (``normal_weight``) the way over the crease is longer and the sheet stays whole.
    (The stretch adds a few point spacings over the bend, 3-4 cm here: at height 0.46 the
    upright sheet's root is 4 cm nearer and still wins: the stretch tips close calls, it
    does not overrule a clearly shorter way.)"""
    pts = _t_junction(height)
    roots = np.array([[0.0, 0.05, 0.0], [0.5, 0.05, height]])
    kw = dict(up=np.array([0.0, 0.0, 1.0]), offset=0.0, spacing=0.01, roots=roots)
    far = (pts[:, 2] == 0) & (pts[:, 0] > 0.55)
    wall = pts[:, 2] > 0.05
    plain = _root_of_points(build_skeleton(pts, **kw))
    assert (plain[far] == 1).mean() > 0.9  # the failure the weighting is for
    bent = _root_of_points(build_skeleton(pts, normal_weight=3.0, **kw))
    assert (bent[far] == 0).all()
    assert (bent[wall] == 1).all()  # the upright sheet keeps its own root


def test_normal_weight_leaves_a_single_rooted_skeleton_unchanged():
    pts = _t_junction(0.46)
    kw = dict(up=np.array([0.0, 0.0, 1.0]), offset=0.0, spacing=0.01, roots=np.array([[0.0, 0.05, 0.0]]))
    a, b = build_skeleton(pts, **kw), build_skeleton(pts, normal_weight=3.0, **kw)
    assert np.array_equal(a.point_node, b.point_node) and np.allclose(a.nodes, b.nodes)


def test_least_axis_is_the_smallest_eigenvector():
    from laiflow.geometry.skeleton.level_sets import least_axis

    rng = np.random.default_rng(4)
    a = rng.normal(size=(500, 3, 3))
    cov = a @ a.transpose(0, 2, 1)
    cov[:50] = np.diag([4.0, 1.0, 1e-9])  # a flat patch: normal z, two eigenvalues apart
    cov[50:60] = np.diag([2.0, 2.0, 0.5])  # a repeated largest eigenvalue
    ref = np.linalg.eigh(cov)[1][:, :, 0]
    got = least_axis(cov)
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", got, ref)).min() > 1 - 1e-9


def test_graph_with_its_nearest_points_is_the_same_graph():
    from laiflow.geometry._core.graph import neighbourhood_graph

    rng = np.random.default_rng(2)
    pts = rng.uniform(size=(3000, 3)) * [1.0, 1.0, 0.01]
    g = neighbourhood_graph(pts, radius=0.03, k=12)
    g2, nn = neighbourhood_graph(pts, radius=0.03, k=12, knn=16)
    assert (g != g2).nnz == 0
    d = np.linalg.norm(pts[nn] - pts[:, None], axis=2)
    assert (nn[:, 0] == np.arange(len(pts))).all() and (np.diff(d, axis=1) >= 0).all()


@pytest.mark.parametrize("clearance", [0.05, 0.7])
def test_level_sets_do_not_join_across_a_sharp_bend_away_from_the_stems(clearance):
    """An upright sheet standing on a flat one, both reached from one root (a second root
    on a patch of its own makes it a cluster of several plants): the level sets round the
    crease hold points of one sheet or of the other, not of both; within ``clearance``
    of a root's vertical (round a stem) they still join across it."""
    step = 0.01
    pts = _t_junction(0.2, step)
    pts = pts[(pts[:, 0] <= 0.5) | (pts[:, 2] == 0)]
    patch = np.array([(2.0 + x, y, 0.0) for x in np.arange(0, 0.1, step) for y in np.arange(0, 0.1, step)])
    pts = np.vstack([pts, patch])
    roots = np.array([[0.0, 0.05, 0.0], [2.05, 0.05, 0.0]])
    kw = dict(up=np.array([0.0, 0.0, 1.0]), offset=0.0, spacing=step, roots=roots, normal_weight=3.0)
    sk = build_skeleton(pts, stem_clearance=clearance, **kw)
    flat = (pts[:, 2] == 0) & (np.abs(pts[:, 0] - 0.5) > 0.03) & (pts[:, 0] < 1.0)
    wall = pts[:, 2] > 0.03
    both = np.intersect1d(sk.point_node[flat], sk.point_node[wall])
    if clearance < 0.5:  # the crease, at x = 0.5, is farther from the root than the clearance
        assert len(both) == 0
    else:  # the crease lies within the clearance: joined as without the rule
        assert len(both) > 0
