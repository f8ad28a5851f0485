"""Two plants whose leaves touch: each leaf stays one leaf, with the stem it grows from (issues 28/29).

Known geometry: two stems 0.3 m apart (1 cm radius, 4 mm sampling) and one flat leaf strip
leaving each towards the other, 6 mm apart in height where they overlap. The benchmark
``benchmarks/leaf_fates.py`` tallies the same failures on the test-field scenes.
"""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.errors import UsageError
from laiflow.geometry.plants.stems import assign_plants, find_stems
from laiflow.geometry.segment.leaves import segment_leaves
from laiflow.geometry.skeleton.level_sets import build_skeleton

SP = 0.004
UP = np.array([0.0, 0.0, 1.0])
GAP = 0.3  # m between the stems


def _stem(x0: float, height: float = 0.3, radius: float = 0.01) -> np.ndarray:
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, SP / radius), np.arange(0, height, SP))
    return np.c_[x0 + radius * np.cos(a.ravel()), radius * np.sin(a.ravel()), z.ravel()]


def _strip(x0: float, x1: float, y0: float, y1: float, z: float) -> np.ndarray:
    x, y = np.meshgrid(np.arange(min(x0, x1), max(x0, x1), SP), np.arange(y0, y1, SP))
    return np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]


def _scene(leaf_a: np.ndarray, leaf_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, true leaf (-1 stem) and true plant (0 at x = 0, 1 at x = GAP) of every point."""
    parts = [(_stem(0.0), -1, 0), (_stem(GAP), -1, 1), (leaf_a, 0, 0), (leaf_b, 1, 1)]
    pts = np.vstack([p for p, _, _ in parts])
    leaf = np.concatenate([np.full(len(p), k) for p, k, _ in parts])
    plant = np.concatenate([np.full(len(p), k) for p, _, k in parts])
    return pts, leaf, plant


def _segment(pts: np.ndarray, plant: np.ndarray | None = None):
    """Stems and leaves; with ``plant``, each point in the skeleton tree of its true plant's stem."""
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    shares = None
    if plant is not None:  # stem i stands on the plant at x = 0 (plant 0) or at x = GAP (plant 1)
        root_of_plant = {int(abs(s.base[0] - GAP) < 0.02): i for i, s in enumerate(stems)}
        shares = np.array([root_of_plant[int(p)] for p in plant])
    sk = build_skeleton(
        pts, up=UP, offset=0.0, spacing=SP, roots=np.array([s.foot for s in stems]), normal_weight=3.0, shares=shares
    )
    return stems, segment_leaves(pts, sk, up=UP, offset=0.0, spacing=SP)


def _kept(pred: np.ndarray, true: np.ndarray, k: int) -> tuple[int, float]:
    """The predicted leaf holding most of true leaf ``k`` and the share of ``k`` it holds."""
    v = pred[true == k]
    ids, n = np.unique(v[v >= 0], return_counts=True)
    return int(ids[np.argmax(n)]), float(n.max() / len(v))


def test_leaves_touching_at_their_tips_stay_with_their_own_stems():
    # the tips overlap over 3 cm midway between the stems, 6 mm apart
    pts, leaf, _ = _scene(_strip(0.011, 0.165, -0.03, 0.03, 0.2), _strip(GAP - 0.011, 0.135, -0.03, 0.03, 0.206))
    stems, seg = _segment(pts)
    assert len(stems) == 2 and seg.n_leaves == 2
    (pa, sa), (pb, sb) = _kept(seg.leaf, leaf, 0), _kept(seg.leaf, leaf, 1)
    assert pa != pb and sa > 0.85 and sb > 0.85
    owner = assign_plants(pts, seg.leaf, stems, spacing=SP)
    base_x = np.array([s.base[0] for s in stems])
    for pred, k in ((pa, 0), (pb, 1)):
        plants = np.unique(owner[seg.leaf == pred])
        assert len(plants) == 1  # a leaf is whole in one plant
        assert abs(base_x[plants[0]] - (0.0 if k == 0 else GAP)) < 0.02  # the stem it grows from


@pytest.mark.parametrize("short_of_the_stem", [0.01, 0.02])
def test_a_leaf_does_not_run_on_through_the_neighbours_stem(short_of_the_stem):
    # plant 0's leaf ends 1-2 cm short of plant 1's stem, at the height plant 1's leaf leaves it,
    # in line with it: end to end they looked like one leaf of 0.57 m on plants 0.3 m tall, the
    # longest "leaves" of the field plots (issues 28/29)
    a = _strip(0.012, GAP - 0.01 - short_of_the_stem, -0.025, 0.025, 0.2)
    pts, leaf, _ = _scene(a, _strip(GAP + 0.012, GAP + 0.3, -0.025, 0.025, 0.2))
    stems, seg = _segment(pts)
    assert len(stems) == 2
    (pa, sa), (pb, sb) = _kept(seg.leaf, leaf, 0), _kept(seg.leaf, leaf, 1)
    assert pa != pb and sa > 0.9 and sb > 0.9


@pytest.mark.xfail(
    strict=True,
    reason="known weakness (issue 29): a leaf lying over its neighbour's leaf most of the way to the "
    "neighbour's stem is cut where the two stems' geodesics meet (skeleton.level_set shares a cluster out "
    "to the nearest root); its far half and the neighbour's leaf come out as mixed pieces",
)
def test_leaf_lying_over_the_neighbours_leaf_stays_whole():
    pts, leaf, _ = _scene(_strip(0.011, 0.28, -0.01, 0.05, 0.206), _strip(GAP - 0.011, 0.12, -0.03, 0.03, 0.2))
    _, seg = _segment(pts)
    (pa, sa), (pb, sb) = _kept(seg.leaf, leaf, 0), _kept(seg.leaf, leaf, 1)
    assert pa != pb and sa > 0.8 and sb > 0.8


def test_with_the_true_share_out_the_leaf_lying_over_the_neighbours_stays_whole():
    # the case above with each point in its own plant's tree: the share-out was the only fault
    pts, leaf, plant = _scene(_strip(0.011, 0.28, -0.01, 0.05, 0.206), _strip(GAP - 0.011, 0.12, -0.03, 0.03, 0.2))
    _, seg = _segment(pts, plant)
    (pa, sa), (pb, sb) = _kept(seg.leaf, leaf, 0), _kept(seg.leaf, leaf, 1)
    assert pa != pb and sa > 0.9 and sb > 0.9


def _stem_at(x0: float, y0: float, height: float = 0.3, radius: float = 0.01) -> np.ndarray:
    return _stem(0.0, height, radius) + np.array([x0, y0, 0.0])


def _crossing_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plant 0 at the origin, its leaf along +x at 20 cm; plant 1 at (0.2, 0.17), its leaf along -y at
    20.6 cm, crossing the first 0.2 m out (6 mm above it) and running on 15 cm beyond.

    Plant 1 reaches the crossing 2.4 cm sooner than plant 0 does along the ground-up plain geodesic
    (0.366 against 0.39 m), plant 0 reaches the far piece of plant 1's leaf only by turning onto it.
    """
    y, x = np.meshgrid(np.arange(-0.15, 0.159, SP), np.arange(0.18, 0.22, SP))
    leaf_b = np.c_[x.ravel(), y.ravel(), np.full(x.size, 0.206)]
    parts = [
        (_stem_at(0.0, 0.0), -1, 0),
        (_stem_at(0.2, 0.17), -1, 1),
        (_strip(0.011, 0.37, -0.02, 0.02, 0.2), 0, 0),
        (leaf_b, 1, 1),
    ]
    pts = np.vstack([p for p, _, _ in parts])
    leaf = np.concatenate([np.full(len(p), k) for p, k, _ in parts])
    plant = np.concatenate([np.full(len(p), k) for p, _, k in parts])
    return pts, leaf, plant


@pytest.mark.parametrize("turn_weight", [None, 0.0])
def test_a_leaf_crossing_the_neighbours_keeps_its_far_piece_in_its_own_tree(turn_weight):
    # the far piece of plant 1's leaf, beyond the crossing, is reached by plant 0's stem only round
    # a 90 degree turn: the turn stretch (default) keeps it in plant 1's tree, the plain share does not
    pts, leaf, plant = _crossing_scene()
    stems = find_stems(pts, up=UP, offset=0.0, spacing=SP)
    assert len(stems) == 2
    sk = build_skeleton(
        pts,
        up=UP,
        offset=0.0,
        spacing=SP,
        roots=np.array([s.foot for s in stems]),
        normal_weight=3.0,
        turn_weight=turn_weight,
    )
    tree_plant = np.array([int(np.hypot(s.foot[0] - 0.2, s.foot[1] - 0.17) < 0.03) for s in stems])
    own = float((tree_plant[sk.node_root[sk.point_node]] == plant)[leaf == 1].mean())
    if turn_weight is None:
        assert own > 0.95
    else:
        assert own < 0.8


def test_a_negative_turn_weight_is_a_usage_error():
    pts, _, _ = _crossing_scene()
    with pytest.raises(UsageError, match="turn_weight must be zero or positive"):
        build_skeleton(pts, up=UP, offset=0.0, spacing=SP, turn_weight=-1.0)


def test_shares_of_the_wrong_length_is_a_usage_error():
    pts, _, _ = _scene(_strip(0.011, 0.165, -0.03, 0.03, 0.2), _strip(GAP - 0.011, 0.135, -0.03, 0.03, 0.206))
    with pytest.raises(UsageError, match="shares must give one root index"):
        build_skeleton(pts, up=UP, offset=0.0, spacing=SP, roots=np.zeros((2, 3)), shares=np.zeros(3, int))


@pytest.fixture(scope="module")
def leaf_fates(benchmark_module):
    return benchmark_module("leaf_fates").leaf_fates


def test_leaf_fates_names_each_failure(leaf_fates):
    # true leaves 0-5 (plants: 0, 1 and 2 of plant 0; 3 and 4 of plant 1; 5 of plant 1), 10 points each
    true = np.repeat(np.arange(6), 10)
    pred = np.full(60, -1)
    stem = np.zeros(60, dtype=bool)
    pred[0:10] = 0  # leaf 0 found whole
    pred[10:14], pred[14:18], pred[18:20] = 1, 2, 3  # leaf 1 split in three
    pred[20:30] = 4  # leaves 2 and 3 in one prediction: merged across plants
    pred[30:40] = 4
    stem[40:47] = True  # leaf 4 mostly stem
    pred[47], pred[48:50] = 4, 5  # (one point of leaf 4 in the merged prediction: IoU 10/21 each)
    pred[50:52] = 6  # leaf 5 mostly no leaf
    fates = leaf_fates(pred, stem, true, {0: 0, 1: 0, 2: 0, 3: 1, 4: 1, 5: 1})
    assert fates == {1: "split", 2: "merged-other-plant", 3: "merged-other-plant", 4: "stem", 5: "unassigned"}
    same = leaf_fates(pred, stem, true, {0: 0, 1: 0, 2: 0, 3: 0, 4: 1, 5: 1})
    assert same[2] == same[3] == "merged-same-plant"


def _stems_at(*xs: float) -> list:
    from laiflow.geometry.plants.stems import Stem

    return [Stem(np.array([x, 0.0, 0.0]), np.array([x, 0.0, 0.0]), UP, 0.3, 0.01) for x in xs]


def test_a_leaf_goes_to_the_stem_its_base_heads_back_to():
    from laiflow.geometry.plants.stems import stem_behind_base

    stems = _stems_at(0.0, 0.15, 0.3)
    # base cut off 11 cm out from the stem at x = 0, 4 cm from the one at 0.15: heading back along -x
    out = np.c_[np.linspace(0.11, 0.6, 12), np.full(12, 0.02), np.linspace(0.3, 0.2, 12)]
    assert stem_behind_base(out, stems, up=UP) == 0
    # a leaf heading back along +x from the same base end: the stems at 0.15 and 0.3 lie on its
    # line behind it, the nearer is its own (the one at 0 lies ahead, under the leaf)
    back = np.c_[np.linspace(0.11, -0.3, 12), np.full(12, 0.02), np.full(12, 0.3)]
    assert stem_behind_base(back, stems, up=UP) == 1
    # one point, no heading: the stem nearest in plan
    assert stem_behind_base(out[:1], stems, up=UP) == 1
