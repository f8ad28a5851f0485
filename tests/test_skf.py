"""Skeleton Kalman Filtering: the filter of Eqs. 2-6 and leaf segmentation on known shapes."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laiflow.evaluate import match_instances
from laiflow.geometry.plants.stems import find_stems
from laiflow.geometry.segment.leaves import LeafRules, segment_leaves
from laiflow.geometry.segment.skf import SkfParams, kalman_model, skf_midribs
from laiflow.geometry.skeleton.level_sets import Skeleton, build_skeleton
from laiflow.testing.shapes import UP, arch, cylinder, plant, ribbon, same_partition

SP = 0.005


def test_kalman_matrices_are_eqs_3_to_5():
    km = kalman_model()
    i3, z3 = np.eye(3), np.zeros((3, 3))
    assert np.array_equal(km.F, np.block([[i3, i3], [z3, i3]]))
    assert np.allclose(km.B @ km.u, np.r_[np.full(3, 0.005), np.full(3, 0.01)])
    assert np.array_equal(km.H, np.hstack([i3, z3]))
    assert np.allclose(km.Q, np.block([[i3 / 4, i3 / 2], [i3 / 2, i3]]))
    assert np.allclose(km.R, 0.01 * i3)
    km2 = kalman_model(dt=2.0, alpha=0.5, sigma=0.3)
    assert np.allclose(km2.Q[:3, :3], 4 * i3) and np.allclose(km2.Q[:3, 3:], 4 * i3)
    assert np.allclose(km2.B @ km2.u, np.r_[np.full(3, 1.0), np.full(3, 1.0)])
    assert np.allclose(km2.R, 0.09 * i3)


def test_one_filter_step_matches_a_hand_computation():
    km = kalman_model()
    x = np.array([1.0, 2.0, 3.0, 0.5, 0.0, -0.5])
    P = np.eye(6)
    xp, Pp = km.predict(x, P)
    # x + v + alpha/2 ; v + alpha
    assert np.allclose(xp, [1.505, 2.005, 2.505, 0.51, 0.01, -0.49])
    # F P F^T + Q per axis: [[1+1+1/4, 1+1/2], [1+1/2, 1+1]]
    assert np.allclose(Pp[0, 0], 2.25) and np.allclose(Pp[0, 3], 1.5) and np.allclose(Pp[3, 3], 2.0)
    z = np.array([2.0, 2.0, 2.0])
    xu, Pu = km.update(xp, Pp, z)
    k_pos, k_vel = 2.25 / 2.26, 1.5 / 2.26
    assert np.allclose(xu[:3], xp[:3] + k_pos * (z - xp[:3]))
    assert np.allclose(xu[3:], xp[3:] + k_vel * (z - xp[:3]))
    assert np.allclose(Pu[0, 0], 2.25 - 2.25 * k_pos)


def _chain_skeleton(nodes: np.ndarray, edges: np.ndarray) -> Skeleton:
    m = len(nodes)
    deg = np.bincount(edges.ravel(), minlength=m)
    kind = np.where(deg <= 1, 1, np.where(deg >= 3, 2, 0)).astype(np.uint8)
    return Skeleton(
        nodes=nodes,
        edges=edges,
        kind=kind,
        point_node=np.arange(m),
        node_spacing=1.0,
        point_geodesic=np.zeros(m),
        node_geodesic=np.zeros(m),
        node_root=np.zeros(m, dtype=np.int64),
        root_nodes=np.array([0]),
        root_points=np.array([0]),
        node_radius=np.zeros(m),
        bin_width=1.0,
    )


@pytest.mark.parametrize(
    "turn_deg, follows",
    [(0, True), (20, True), (40, True), (70, False), (90, False), (135, False)],
)
def test_trajectory_stops_at_the_first_sharp_turn(turn_deg, follows):
    a = np.deg2rad(turn_deg)
    first = np.stack([np.arange(8.0), np.zeros(8), np.zeros(8)], axis=1)
    d = np.array([np.cos(a), np.sin(a), 0.0])
    second = first[-1] + np.arange(1, 6)[:, None] * d
    nodes = np.concatenate([first, second]) * 0.02  # any unit: SKF works in node spacings
    edges = np.stack([np.arange(12), np.arange(1, 13)], axis=1)
    sk = _chain_skeleton(nodes, edges)
    sk = Skeleton(**{**{f: getattr(sk, f) for f in sk.__dataclass_fields__ if f != "_adj"}, "node_spacing": 0.02})
    md = skf_midribs(sk, starts=[0])[0]
    assert len(md.nodes) == (13 if follows else 8)
    assert md.nodes[0] == 0


def _segment(points, *, with_stems=True, **kw):
    stems = find_stems(points, up=UP, offset=0.0, spacing=SP) if with_stems else []
    sk = build_skeleton(points, up=UP, offset=0.0, spacing=SP, roots=[s.foot for s in stems] or None)
    return segment_leaves(points, sk, up=UP, offset=0.0, spacing=SP, **kw)


def _strip(start, end, seed, width=0.05):
    t = np.linspace(0.0, 1.0, 80)[:, None]
    d = np.asarray(end, float) - np.asarray(start, float)
    return ribbon(np.asarray(start) + t * d, np.cross(UP, d), width, SP, seed)


ACUTE_V = pytest.mark.xfail(
    strict=True,  # seeds 0 and 1; seed 2 happens to split and is an ordinary case below
    reason="known weakness: level sets round an acute vertex over several nodes, each turn under d_threshold "
    "(coasting across a missed measurement, max_skip=2, splits it: see the next test)",
)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_acute_v_is_split_when_trajectories_coast_across_missed_nodes(seed):
    h = np.deg2rad(20)
    a = _strip([0, 0, 0.1], [0.35 * np.cos(h), 0.35 * np.sin(h), 0.1], seed)
    b = _strip([0, 0, 0.1], [0.35 * np.cos(h), -0.35 * np.sin(h), 0.1], seed + 10)
    p = np.concatenate([a, b])
    truth = np.r_[np.zeros(len(a)), np.ones(len(b))].astype(int)
    seg = _segment(p, with_stems=False, skf_params=SkfParams(max_skip=2))
    sc = match_instances(seg.leaf, truth, threshold=0.8)
    assert (sc.recall, sc.precision) == (1.0, 1.0)


@pytest.mark.parametrize(
    ("opening_deg", "seed"),
    [pytest.param(40, 0, marks=ACUTE_V), pytest.param(40, 1, marks=ACUTE_V), (40, 2)]
    + [(o, s) for o in (60, 90) for s in (0, 1, 2)],
)
def test_v_of_two_touching_strips_is_split(opening_deg, seed):
    h = np.deg2rad(opening_deg / 2)
    a = _strip([0, 0, 0.1], [0.35 * np.cos(h), 0.35 * np.sin(h), 0.1], seed)
    b = _strip([0, 0, 0.1], [0.35 * np.cos(h), -0.35 * np.sin(h), 0.1], seed + 10)
    p = np.concatenate([a, b])
    truth = np.r_[np.zeros(len(a)), np.ones(len(b))].astype(int)
    seg = _segment(p, with_stems=False)
    sc = match_instances(seg.leaf, truth, threshold=0.8)
    assert (sc.recall, sc.precision) == (1.0, 1.0)


@pytest.mark.xfail(
    strict=True,
    reason="known weakness: the level set at a crossing swallows the crossing strip far from its midline, "
    "so the step onto it is several node spacings long and Eq. 6 rejects it",
)
@pytest.mark.parametrize("seed", [0, 1])
def test_x_of_two_crossing_strips_is_split(seed):
    a = _strip([-0.2, -0.2, 0.1], [0.2, 0.2, 0.1], seed)
    b = _strip([-0.2, 0.2, 0.103], [0.2, -0.2, 0.103], seed + 5)
    p = np.concatenate([a, b])
    truth = np.r_[np.zeros(len(a)), np.ones(len(b))].astype(int)
    seg = _segment(p, with_stems=False)
    sc = match_instances(seg.leaf, truth, threshold=0.7)
    assert (sc.recall, sc.precision) == (1.0, 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_single_leaf_stays_whole(seed):
    rng = np.random.default_rng(seed)
    cl = arch([0, 0, 0.2], [np.cos(seed), np.sin(seed), 0], rng.uniform(0.3, 0.6), rng.uniform(10, 50), 1.0)
    p = ribbon(cl, np.cross(UP, [np.cos(seed), np.sin(seed), 0]), rng.uniform(0.04, 0.09), SP, rng)
    seg = _segment(p, with_stems=False)
    assert seg.n_leaves == 1
    assert (seg.leaf == 0).mean() > 0.97


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_l_shaped_stem_and_leaf(seed):
    stem = cylinder([0, 0, 0], UP, 0.011, 0.45, SP, seed)
    leaf = _strip([0.012, 0, 0.3], [0.45, 0, 0.32], seed + 1, width=0.06)
    p = np.concatenate([stem, leaf])
    seg = _segment(p)
    assert seg.n_leaves == 1
    assert seg.stem[: len(stem)].mean() > 0.95
    assert (seg.leaf[len(stem) :] == 0).mean() > 0.95


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_curved_drooping_strip_on_a_vertical_cylinder(seed):
    stem = cylinder([0, 0, 0], UP, 0.012, 0.5, SP, seed)
    cl = arch([0.013, 0, 0.35], [1, 0, 0], 0.55, 45, 2.2)  # rises, arches, tip hangs down
    leaf = ribbon(cl, [0, 1, 0], 0.07, SP, seed + 1)
    p = np.concatenate([stem, leaf])
    seg = _segment(p)
    assert seg.n_leaves == 1
    assert (seg.leaf[len(stem) :] == 0).mean() > 0.95
    assert seg.stem[: len(stem)].mean() > 0.9
    tip = leaf[np.argmax(np.linalg.norm(leaf[:, :2], axis=1))]
    assert np.linalg.norm(seg.midribs[0][0] - tip) < 0.03  # midrib ordered tip to base


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_leaf_with_a_big_hole_is_not_over_segmented(seed):
    stem = cylinder([0, 0, 0], UP, 0.011, 0.45, SP, seed)
    cl = arch([0.012, 0, 0.3], [1, 0, 0], 0.5, 20, 0.5)
    leaf = ribbon(cl, [0, 1, 0], 0.09, SP, seed + 1, hole=((0.25, 0.005 * seed), 0.03))
    p = np.concatenate([stem, leaf])
    seg = _segment(p)
    assert seg.n_leaves == 1
    assert (seg.leaf[len(stem) :] == 0).mean() > 0.95


@pytest.mark.parametrize("seed", range(6))
def test_synthetic_plant_recall_and_precision(seed):
    p, truth = plant(seed, spacing=SP, hole_leaf=seed % 3)
    seg = _segment(p)
    sc = match_instances(seg.leaf, truth)
    assert sc.recall >= 0.9 and sc.precision >= 0.9
    stem = truth < 0
    assert (seg.stem & stem).sum() / (seg.stem | stem).sum() > 0.8


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_row_permutation_gives_the_same_segmentation(seed):
    p, _ = plant(seed % 7, spacing=0.007, n_leaves=4)
    perm = np.random.default_rng(seed).permutation(len(p))
    s1, s2 = _segment(p), _segment(p[perm])
    assert np.array_equal(s1.leaf[perm], s2.leaf)
    assert np.array_equal(s1.stem[perm], s2.stem)


@pytest.mark.parametrize("scale, angle", [(1.0, 0.7), (1000.0, 2.0), (0.01, -1.1)])
def test_rotation_and_scale_invariance(scale, angle):
    p, truth = plant(4, spacing=SP, n_leaves=5)
    c, s = np.cos(angle), np.sin(angle)
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    q = (p @ tilt.T) * scale + np.array([3.0, -2.0, 5.0]) * scale
    up = tilt @ UP
    off = -float(np.array([3.0, -2.0, 5.0]) * scale @ up)
    stems = find_stems(
        q,
        up=up,
        offset=off,
        spacing=SP * scale,
        max_diameter=0.06 * scale,
        min_length=0.05 * scale,
        search_height=0.4 * scale,
    )
    sk = build_skeleton(q, up=up, offset=off, spacing=SP * scale, roots=[x.foot for x in stems])
    seg = segment_leaves(q, sk, up=up, offset=off, spacing=SP * scale)
    ref = _segment(p)
    assert same_partition(seg.leaf, ref.leaf)
    assert match_instances(seg.leaf, truth).recall == 1.0


def _line_fragments(turn_deg, gap, rng):
    """Two point fragments along x then turning by ``turn_deg``; geodesic grows from the first's start."""
    rng = np.random.default_rng(rng)
    t = np.linspace(0.0, 0.2, 40)[:, None]
    a = np.array([0.0, 0.0, 0.1]) + t * [1.0, 0.0, 0.0]
    th = np.deg2rad(turn_deg)
    d = np.array([np.cos(th), np.sin(th), 0.0])
    b = a[-1] + (gap + t) * d
    pts = np.concatenate([a, b]) + rng.normal(0.0, 1e-4, (80, 3))
    geo = np.r_[t.ravel(), 0.2 + gap + t.ravel()]
    return pts, np.r_[np.zeros(40), np.ones(40)].astype(int), [a[::-1], b[::-1]], geo


@pytest.mark.parametrize(
    "turn_deg, gap_ns, merged",
    [
        (0, 0.5, True),
        (10, 2.0, True),
        (20, 3.5, True),
        (35, 1.0, True),
        (0, 6.0, False),
        (45, 1.0, False),
        (50, 1.0, False),
        (180, 1.0, False),
    ],
)
def test_fragments_continuing_each_other_are_merged(turn_deg, gap_ns, merged):
    from laiflow.geometry.segment.fragments import merge_fragments

    ns = 0.02
    pts, lab, mids, geo = _line_fragments(turn_deg, gap_ns * ns, turn_deg)
    out, new_mid, remap = merge_fragments(pts, lab, mids, geo, node_spacing=ns)
    assert (len(new_mid) == 1) == merged
    assert len(np.unique(out)) == len(new_mid) and (remap[lab] == out).all()
    if merged:
        assert np.allclose(new_mid[0][0], mids[1][0]) and np.allclose(new_mid[0][-1], mids[0][-1])  # tip first


def test_two_leaves_leaving_one_junction_are_not_merged():
    from laiflow.geometry.segment.fragments import merge_fragments

    t = np.linspace(0.0, 0.2, 40)[:, None]
    a = np.array([0.0, 0.0, 0.1]) + t * [1.0, 0.0, 0.0]
    b = np.array([-0.01, 0.0, 0.1]) - t * [1.0, 0.0, 0.0]
    pts = np.concatenate([a, b])
    geo = np.r_[t.ravel(), t.ravel()]  # both grow away from the junction
    lab = np.r_[np.zeros(40), np.ones(40)].astype(int)
    out, new_mid, _ = merge_fragments(pts, lab, [a[::-1], b[::-1]], geo, node_spacing=0.02)
    assert len(new_mid) == 2 and (out == lab).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_leaf_looping_back_onto_the_stem_is_a_leaf_not_stem(seed):
    # both ends touch the stem: no skeleton endpoint, so SKF has no trajectory on it
    rng = np.random.default_rng(seed)
    stem = cylinder([0, 0, 0], UP, 0.011, 0.5, SP, seed)
    a = np.linspace(0.0, np.pi, 200)
    r = rng.uniform(0.09, 0.13)
    centre = np.stack([0.013 + 1.3 * r * np.sin(a), np.zeros_like(a), 0.3 - r * np.cos(a)], axis=1)
    p = np.concatenate([stem, ribbon(centre, [0, 1, 0], 0.05, SP, seed + 1, taper=False)])
    seg = _segment(p)
    assert seg.n_leaves == 1
    assert (seg.leaf[len(stem) :] == 0).mean() > 0.95
    assert seg.stem[: len(stem)].mean() > 0.95


@pytest.mark.parametrize("seed", [0, 1])
def test_a_bare_stem_has_no_leaves(seed):
    p = cylinder([0, 0, 0], UP, 0.011, 0.5, SP, seed)
    seg = _segment(p)
    assert seg.n_leaves == 0
    assert (seg.leaf == -1).all() and seg.stem.mean() > 0.95


@pytest.mark.parametrize(
    "seed, free_len, stub, n_leaves",
    [
        (0, 8.0, 0.0, 2),
        (1, 8.0, 0.0, 2),
        (2, 8.0, 0.0, 2),
        (3, 8.0, 0.0, 2),
        (0, 1.0, 0.0, 3),
        (1, 1.0, 0.0, 3),
        (0, 1.0, 6.0, 2),
        (1, 1.0, 6.0, 2),
        (2, 8.0, 6.0, 2),
    ],
)
def test_short_piece_away_from_the_stem_is_not_a_leaf_but_a_short_leaf_at_the_stem_is(seed, free_len, stub, n_leaves):
    # node spacing is 4 point spacings (2 cm): the spur and the short leaf span ~5 node spacings
    rng = np.random.default_rng(seed)
    stem = cylinder([0, 0, 0], UP, 0.011, 0.5, SP, seed)
    leaf = _strip([0.012, 0, 0.3], [0.45, 0, 0.32], seed + 1, width=0.05)
    x0 = rng.uniform(0.25, 0.3)
    spur = _strip([x0, 0.02, 0.31], [x0 + 0.03, 0.12, 0.31], seed + 2, width=0.03)
    short = _strip([-0.012, 0, 0.42], [-0.11, 0, 0.44], seed + 3, width=0.04)
    p = np.concatenate([stem, leaf, spur, short])
    # either rule takes the spur: the short-trajectory rule (step 3) or the stub step (7, off with 0)
    seg = _segment(p, leaf_rules=LeafRules(min_free_leaf_length=free_len, max_stub_length=stub))
    n0, n1, n2 = len(stem), len(stem) + len(leaf), len(stem) + len(leaf) + len(spur)
    assert seg.n_leaves == n_leaves
    if n_leaves == 3:  # without either rule the spur is a leaf of its own
        return
    main = np.bincount(seg.leaf[n0:n1][seg.leaf[n0:n1] >= 0]).argmax()
    assert (seg.leaf[n0:n1] == main).mean() > 0.9 and (seg.leaf[n1:n2] == main).mean() > 0.9
    assert (seg.leaf[n2:] == 1 - main).mean() > 0.8
    assert seg.stem[:n0].mean() > 0.9


@pytest.mark.parametrize("seed, offset", [(0, 0.02), (1, -0.02), (2, 0.018)])
def test_the_far_side_of_a_long_slot_stays_with_its_leaf(seed, offset):
    # an off-centre slot splits the level sets in two chains for ~10 node spacings; SKF follows the
    # wide side; the second round must not make the narrow side a leaf (both its ends touch the leaf)
    stem = cylinder([0, 0, 0], UP, 0.011, 0.45, SP, seed)
    leaf = ribbon(np.array([[0.012, 0, 0.3], [0.55, 0, 0.3]]), [0, 1, 0], 0.09, SP, seed + 1, taper=False)
    slot = (leaf[:, 0] > 0.1) & (leaf[:, 0] < 0.42) & (np.abs(leaf[:, 1] - offset) < 0.012)
    leaf = leaf[~slot]
    p = np.concatenate([stem, leaf])
    for rounds in (1, 2):
        seg = _segment(p, leaf_rules=LeafRules(rounds=rounds))
        assert seg.n_leaves == 1
        assert (seg.leaf[len(stem) :] == 0).mean() > 0.95


@pytest.mark.parametrize("bend_deg", [30, 60, 80])
@pytest.mark.parametrize("seed", [0, 1])
def test_a_sharply_bent_leaf_stays_one_leaf_in_every_round(bend_deg, seed):
    # the level sets round the bend, so the tip trajectory reaches the stem and no base piece is left
    stem = cylinder([0, 0, 0], UP, 0.011, 0.45, SP, seed)
    b = np.deg2rad(bend_deg)
    centre = np.array([[0.012, 0, 0.3], [0.25, 0, 0.3], [0.25 + 0.25 * np.cos(b), 0, 0.3 - 0.25 * np.sin(b)]])
    p = np.concatenate([stem, ribbon(centre, [0, 1, 0], 0.06, SP, seed + 1)])
    for rounds in (1, 2):
        seg = _segment(p, leaf_rules=LeafRules(rounds=rounds))
        assert seg.n_leaves == 1
        assert (seg.leaf[len(stem) :] == 0).mean() > 0.95


def test_the_skf_stage_defaults_are_the_geometry_defaults():
    """The segment.skf stage's parameters default to the one copy in SkfParams, TrunkRules and LeafRules."""
    from laiflow.geometry.segment.trunk import TrunkRules, trunk_nodes
    from laiflow.stages.segment import Skf

    assert Skf().options() == (SkfParams(), TrunkRules(), LeafRules())
    custom = Skf(Skf.Params(max_skip=2, rounds=1, stem_top_offset=0.0)).options()
    assert (custom[0].max_skip, custom[2].rounds, custom[1].stem_top_offset) == (2, 1, 0.0)
    kw = inspect.signature(kalman_model).parameters
    assert (kw["alpha"].default, kw["sigma"].default) == (SkfParams().alpha, SkfParams().sigma)
    kw = inspect.signature(trunk_nodes).parameters
    assert (kw["max_tilt"].default, kw["top_offset"].default) == (
        TrunkRules().max_stem_tilt,
        TrunkRules().stem_top_offset,
    )


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: SkfParams(d_threshold=0.0), "d_threshold must be positive"),
        (lambda: LeafRules(rounds=0), "rounds must be at least 1"),
    ],
)
def test_bad_segmentation_options_fail_when_made(make, match):
    from laiflow.errors import UsageError

    with pytest.raises(UsageError, match=match):
        make()


def _hanging_midrib(start, elevation_deg, straight, radius, tip_deg, drop, ds=0.002):
    """Centre line along +x: straight at ``elevation_deg``, an arc of ``radius`` turning down until it points
    ``tip_deg`` from up, then straight on until the tip is ``drop`` below the highest point (metres)."""
    p, a = np.asarray(start, float), np.deg2rad(elevation_deg)
    out = [p]

    def step(p, a):
        return p + ds * np.array([np.cos(a), 0.0, np.sin(a)])

    for _ in range(int(straight / ds)):
        out.append(p := step(p, a))
    a_end = np.deg2rad(90.0 - tip_deg)
    while a > a_end:
        a -= ds / radius
        out.append(p := step(p, a))
    top = max(q[2] for q in out)
    while p[2] > top - drop:
        out.append(p := step(p, a_end))
    return np.array(out)


@pytest.mark.parametrize(("seed", "radius"), [(0, 0.05), (1, 0.08), (2, 0.12)])
def test_a_leaf_arching_over_and_hanging_20_cm_stays_whole(seed, radius):
    # the midrib turns 150 degrees (60 above the horizontal to straight down) on a 5-12 cm radius,
    # 2-4 node spacings, and the tip hangs 20 cm below its top, beside the stem: one leaf, none of it stem
    stem = cylinder([0, 0, 0], UP, 0.011, 0.6, SP, seed)
    leaf = ribbon(_hanging_midrib([0.012, 0, 0.3], 60, 0.08, radius, 180, 0.2), [0, 1, 0], 0.07, SP, seed + 1)
    seg = _segment(np.concatenate([stem, leaf]))
    assert seg.n_leaves == 1
    assert (seg.leaf[len(stem) :] == 0).mean() > 0.95
    assert seg.stem[: len(stem)].mean() > 0.95


@pytest.mark.xfail(
    strict=True,
    reason="known weakness (issue 28): where the next leaf up rests on an arch, the trajectory from the hanging "
    "tip runs over the arch onto the straighter upper leaf; the arch's rising base and the upper leaf's tip "
    "are left as leaves of their own. The wrong pairing is the smoother one (A turns about 90 degrees under "
    "B's contact), so no midrib model helps; measured without effect: a Mahalanobis gate, a turn-angle gate, "
    "a constant-turn-rate prediction, Q x 0.1 and x 0.03, level sets split at 1.6-2 samplings into sheets",
)
@pytest.mark.parametrize("seed", [0, 1])
def test_an_arching_leaf_with_the_next_leaf_resting_on_its_arch_is_two_leaves(seed):
    stem = cylinder([0, 0, 0], UP, 0.011, 0.6, SP, seed)
    mid = _hanging_midrib([0.012, 0, 0.3], 45, 0.1, 0.1, 170, 0.2)
    a = ribbon(mid, [0, 1, 0], 0.07, SP, seed + 1)
    b = ribbon(arch([0.012, 0, mid[:, 2].max() + 0.008], [1, 0, 0], 0.3, 0.0, 0.4), [0, 1, 0], 0.06, SP, seed + 2)
    p = np.concatenate([stem, a, b])
    truth = np.r_[np.full(len(stem), -1), np.zeros(len(a)), np.ones(len(b))].astype(int)
    seg = _segment(p)
    sc = match_instances(seg.leaf, truth, threshold=0.8)
    assert (sc.recall, sc.precision) == (1.0, 1.0)


def _two_leaf_skeleton(wobble: float, attached: bool) -> tuple[Skeleton, np.ndarray, np.ndarray]:
    """A stem of 15 nodes (node spacing 1); leaf A leaves it at node 5, straight, 20 nodes; leaf B leaves it
    at node 10 (or, not ``attached``, starts 4 spacings off it), 20 nodes whose centroids wobble ``wobble``
    across, and rests on A at its 11th node. Returns the skeleton and the node indices of A and B."""
    k = np.arange(1, 21.0)
    stem = np.stack([np.zeros(15), np.zeros(15), np.arange(15.0)], axis=1)
    a = np.stack([k, np.zeros(20), 5 + 0.2 * k], axis=1)
    b = np.stack([k + (0 if attached else 4), wobble * (-1.0) ** k, 10 - 0.25 * k], axis=1)
    nodes = np.concatenate([stem, a, b])
    ia, ib = 15 + np.arange(20), 35 + np.arange(20)
    edges = [(i, i + 1) for i in range(14)] + [(5, int(ia[0]))] + ([(10, int(ib[0]))] if attached else [])
    edges += [(int(ia[i]), int(ia[i + 1])) for i in range(19)] + [(int(ib[i]), int(ib[i + 1])) for i in range(19)]
    edges.append((int(ia[10 if attached else 14]), int(ib[10])))  # B rests on A
    return _one_root_skeleton(nodes, edges, np.r_[np.arange(15.0), 5 + k, 10 + k]), ia, ib


def _one_root_skeleton(nodes: np.ndarray, edges: list[tuple[int, int]], geo: np.ndarray) -> Skeleton:
    """A skeleton of one node per point, rooted at node 0, node spacing 1; the first 15 nodes are a stem of
    radius 0.5, the others leaf nodes of radius 2."""
    e = np.sort(np.array(edges), axis=1)
    m = len(nodes)
    deg = np.bincount(e.ravel(), minlength=m)
    return Skeleton(
        nodes=nodes,
        edges=e,
        kind=np.where(deg <= 1, 1, np.where(deg >= 3, 2, 0)).astype(np.uint8),
        point_node=np.arange(m),
        node_spacing=1.0,
        point_geodesic=geo,
        node_geodesic=geo,
        node_root=np.zeros(m, dtype=np.int64),
        root_nodes=np.array([0]),
        root_points=np.array([0]),
        node_radius=np.r_[np.full(15, 0.5), np.full(m - 15, 2.0)],
        bin_width=1.0,
    )


@pytest.mark.parametrize(("wobble", "attached", "n_leaves"), [(0.0, True, 2), (0.7, True, 2), (0.7, False, 1)])
def test_a_leaf_leaving_the_stem_that_no_trajectory_follows_is_not_given_to_the_leaf_it_rests_on(
    wobble, attached, n_leaves
):
    # B's centroids wobble 1.4 node spacings from node to node: every trajectory on it stops within two
    # nodes, so no trajectory claims it. Leaving the stem, it is a leaf of its own (before, spread along the
    # skeleton, it went whole to A, which it rests on); not reaching the stem, it is a piece of A.
    sk, ia, ib = _two_leaf_skeleton(wobble, attached)
    seg = segment_leaves(sk.nodes, sk, up=UP, offset=0.0, spacing=0.25)
    assert seg.n_leaves == n_leaves
    assert seg.stem[:15].all()
    assert len(set(seg.leaf[ia].tolist())) == 1 and len(set(seg.leaf[ib].tolist())) == 1
    assert (seg.leaf[ia[0]] != seg.leaf[ib[0]]) == (n_leaves == 2)


def _v_skeleton(wobble: float, n: int = 15) -> tuple[Skeleton, np.ndarray, np.ndarray]:
    """A stem of 15 nodes (node spacing 1) whose trunk ends below a junction node 0.6 off its axis, from
    which leaves A (+x) and B (-x) rise at 45 degrees, ``n`` nodes each, their centroids wobbling
    ``wobble`` across: the top two leaves of a plant leaving the stem where the trunk climb stops."""
    stem = np.stack([np.zeros(15), np.zeros(15), np.arange(15.0)], axis=1)
    j = np.array([[0.6, 0.0, 14.6]])
    k = np.arange(1, n + 1.0)
    side = np.c_[np.zeros(n), wobble * (-1.0) ** k, np.zeros(n)]
    a = j + k[:, None] * np.array([0.7, 0.0, 0.7]) + side
    b = j + k[:, None] * np.array([-0.7, 0.0, 0.7]) + side
    nodes = np.concatenate([stem, j, a, b])
    ia, ib = 16 + np.arange(n), 16 + n + np.arange(n)
    edges = [(i, i + 1) for i in range(14)] + [(14, 15), (15, int(ia[0])), (15, int(ib[0]))]
    edges += [(int(ia[i]), int(ia[i + 1])) for i in range(n - 1)] + [(int(ib[i]), int(ib[i + 1])) for i in range(n - 1)]
    return _one_root_skeleton(nodes, edges, np.r_[np.arange(15.0), 14.8, 14.8 + k, 14.8 + k]), ia, ib


@pytest.mark.parametrize("wobble", [0.0, 0.7])
def test_two_leaves_leaving_the_stem_top_that_no_trajectory_follows_are_two_leaves(wobble):
    # with wobbling centroids no trajectory claims either leaf, and the unclaimed piece they make
    # together leaves the stem: it was one "leaf" running from A's tip through the junction to B's
    # (on the 200-plant field plot a 3 m "leaf" on a plant 0.66 m tall, issues 28/29)
    sk, ia, ib = _v_skeleton(wobble)
    seg = segment_leaves(sk.nodes, sk, up=UP, offset=0.0, spacing=0.25)
    assert seg.n_leaves == 2
    assert len(set(seg.leaf[ia].tolist())) == 1 and len(set(seg.leaf[ib].tolist())) == 1
    assert seg.leaf[ia[0]] != seg.leaf[ib[0]]
