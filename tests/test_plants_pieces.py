"""Every plant's stem found, no fragment counted as a leaf (issue 28, item 3): geometry with known answers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from laiflow.cloud import Cloud, PointClass
from laiflow.flow.data import FlowData, GroundPlane, Leaf, Plant
from laiflow.geometry.plants.pieces import MIN_LEAF_SHARE, absorb_pieces, small_pieces, surrounds
from laiflow.stages.plants import Stems
from laiflow.stages.traits import MAX_LEAF_TO_HEIGHT, PlantTraits
from laiflow.testing.fixtures import make_run_context

SP = 0.004  # m, sampling


def _strip(x0, x1, y0, y1, z):
    x, y = np.meshgrid(np.arange(x0, x1, SP), np.arange(y0, y1, SP))
    return np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]


def _stem(height=0.8, r=0.01):
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, SP / r), np.arange(0, height, SP))
    return np.c_[r * np.cos(a.ravel()), r * np.sin(a.ravel()), z.ravel()]


def test_small_pieces_are_judged_against_their_own_plant():
    sizes = {0: 2000, 1: 2400, 2: 2200, 3: 150, 10: 90, 11: 100, 12: 95, 13: 5}
    owner = {0: 0, 1: 0, 2: 0, 3: 0, 10: 1, 11: 1, 12: 1, 13: 1}
    # 150 points is a fragment beside leaves of 2000+ but a small plant's leaves are as small
    assert small_pieces(sizes, owner) == [3, 13]
    assert small_pieces({0: 10, 1: 1000}, {0: 0, 1: 0}) == []  # two leaves: no typical leaf


def test_a_fragment_joins_the_leaf_it_touches_the_stem_or_nothing():
    stem = _stem()
    leaf = _strip(0.012, 0.4, -0.03, 0.03, 0.3)
    tip = _strip(0.4, 0.43, -0.01, 0.01, 0.3)  # the leaf's cut-off tip, touching it
    bud = _stem(0.05, 0.004) + [0.0, 0.0, 0.8]  # on top of the stem
    tuft = _strip(0.6, 0.62, 0.3, 0.32, 0.5)  # alone in the air
    pts = np.vstack([stem, leaf, tip, bud, tuft])
    n = np.cumsum([0, len(stem), len(leaf), len(tip), len(bud), len(tuft)])
    lid = np.full(len(pts), -1)
    for k, (a, b) in enumerate(itertools.pairwise(n[1:])):
        lid[a:b] = k  # leaf 0, tip 1, bud 2, tuft 3
    is_stem = np.zeros(len(pts), bool)
    is_stem[: n[1]] = True
    assert absorb_pieces(pts, lid, is_stem, [1, 2, 3], touch=3 * SP) == {1: 0, 2: -2, 3: -1}


def _plant_data(with_stem: bool, leaf_length: float) -> FlowData:
    stem = _stem()
    leaves = [_strip(0.012, 0.4, -0.03, 0.03, z) for z in (0.2, 0.4, 0.6)]
    pts = np.vstack([stem, *leaves])
    cloud = Cloud(pts)
    cls = np.full(len(pts), PointClass.LEAF, dtype=np.uint8)
    cls[: len(stem)] = PointClass.STEM if with_stem else PointClass.LEAF
    cloud.cls[:] = cls
    cloud.plant_id[:] = 0
    lid = np.concatenate(
        [np.full(len(stem), 0 if not with_stem else -1)] + [np.full(len(l), i) for i, l in enumerate(leaves)]
    )
    cloud.leaf_id[:] = lid
    data = FlowData(cloud=cloud, up=np.array([0.0, 0.0, 1.0]))
    data.ground = GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, False, "test")
    data.spacing = SP
    data.plants = {0: Plant(id=0, base_m=np.zeros(3))}
    for i in range(3):
        data.leaves[i] = Leaf(id=i, plant_id=0, n_points=int((lid == i).sum()), length_m=0.39, area_m2=0.02)
    data.leaves[2].length_m = leaf_length
    return data


@pytest.mark.parametrize("with_stem", [True, False])
def test_a_plant_whose_stem_got_no_points_is_a_warning(with_stem):
    ctx = make_run_context(0, stage_id="traits.plant")
    PlantTraits().run(_plant_data(with_stem, 0.39), ctx)
    warned = [w for w in ctx.warnings if w["code"] == "plant_without_stem"]
    assert bool(warned) == (not with_stem)
    if warned:
        assert "plant 0" in warned[0]["message"] and "--up" in warned[0]["message"]


def test_a_leaf_far_longer_than_its_plant_is_tall_is_a_warning():
    ctx = make_run_context(0, stage_id="traits.plant")
    data = PlantTraits().run(_plant_data(True, 1.3), ctx)
    h = data.plants[0].height_m
    assert h == pytest.approx(0.8, abs=0.01)
    assert 1.3 > MAX_LEAF_TO_HEIGHT * h
    (w,) = [w for w in ctx.warnings if w["code"] == "leaf_longer_than_plant"]
    assert "leaf 2 of plant 0" in w["message"]
    ctx = make_run_context(0, stage_id="traits.plant")
    PlantTraits().run(_plant_data(True, 0.39), ctx)
    assert not [w for w in ctx.warnings if w["code"] == "leaf_longer_than_plant"]


def test_the_stems_stage_never_counts_a_fragment_as_a_leaf():
    stem = _stem()
    leaves = [_strip(0.012, 0.4, -0.03, 0.03, z) for z in (0.2, 0.4, 0.6)]
    tip = _strip(0.4, 0.42, -0.008, 0.008, 0.6)  # 2 % of a leaf's points: the top leaf's tip, cut off
    pts = np.vstack([stem, *leaves, tip])
    cloud = Cloud(pts)
    cloud.cls[:] = PointClass.LEAF
    cloud.cls[: len(stem)] = PointClass.STEM
    lid = np.concatenate([np.full(len(stem), -1)] + [np.full(len(p), i) for i, p in enumerate([*leaves, tip])])
    cloud.leaf_id[:] = lid
    data = FlowData(cloud=cloud, up=np.array([0.0, 0.0, 1.0]))
    data.ground = GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, True, "test")
    data.spacing = SP
    data.clusters = np.zeros(len(pts), dtype=np.int64)
    data.leaves = {i: Leaf(id=i, n_points=int((lid == i).sum())) for i in range(4)}
    assert len(tip) < MIN_LEAF_SHARE * len(leaves[0])
    out = Stems().run(data, make_run_context(0, stage_id="plants.stems"))
    assert sorted(out.leaves) == [0, 1, 2]
    assert (out.cloud.leaf_id[-len(tip) :] == 2).all()  # joined the leaf it touches
    assert out.leaves[2].n_points == len(leaves[2]) + len(tip)
    assert len(out.plants) == 1


def test_a_piece_that_reaches_neither_the_soil_nor_a_stem_is_no_plant():
    """Two plants on the soil; the hanging tip of A's leaf, a column 10-30 cm up, was a third 'stem'."""
    parts, lids = [], []
    for k, x0 in enumerate((0.0, 0.6)):
        parts.append(_stem() + [x0, 0, 0])
        lids.append(np.full(len(parts[-1]), -1))
        for i, z in enumerate((0.3, 0.5)):
            parts.append(_strip(x0 + 0.012, x0 + 0.3, -0.03, 0.03, z))
            lids.append(np.full(len(parts[-1]), 2 * k + i))
    tip = _stem(0.2, 0.01) + [0.3 + 0.012, 0.0, 0.1]  # hangs from A's lower leaf end (z 0.3) down to 10 cm
    parts.append(tip)
    lids.append(np.full(len(tip), 9))
    pts, lid = np.vstack(parts), np.concatenate(lids)
    cloud = Cloud(pts)
    cloud.cls[:] = np.where(lid < 0, PointClass.STEM, PointClass.LEAF)
    cloud.leaf_id[:] = lid
    data = FlowData(cloud=cloud, up=np.array([0.0, 0.0, 1.0]))
    data.ground = GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, True, "test")
    data.spacing = SP
    data.clusters = np.zeros(len(pts), dtype=np.int64)
    data.leaves = {i: Leaf(id=i, n_points=int((lid == i).sum())) for i in (0, 1, 2, 3, 9)}
    assert len(data.scene_stems()) == 3  # the tip is a stem column, in mid-air
    ctx = make_run_context(0, stage_id="plants.stems")
    out = Stems().run(data, ctx)
    assert len(out.plants) == 2
    a = out.leaves[0].plant_id
    assert out.leaves[9].plant_id == a and (out.cloud.plant_id[lid == 9] == a).all()
    assert any(w["code"] == "floating_plant" for w in ctx.warnings)


@pytest.mark.parametrize(
    ("arc_deg", "offset", "expected"),
    [(360, 0.0, True), (240, 0.0, True), (120, 0.0, False), (360, 0.15, False), (360, 0.08, True)],
)
def test_a_pot_surrounds_the_stem_foot_and_a_leaf_to_one_side_does_not(arc_deg, offset, expected):
    # a pot's wall (a ring of radius 0.1 m, tilted up around any axis) around a foot at the origin: the
    # foot lies inside the ring's plan hull while the arc spans more than half a turn and the ring's
    # centre is within its radius of the foot; a leaf-like strip to one side never surrounds it
    rng = np.random.default_rng(0)
    a = np.deg2rad(rng.uniform(0, arc_deg, 400))
    ring = np.c_[offset + 0.1 * np.cos(a), 0.1 * np.sin(a), rng.uniform(-0.1, 0, 400)]
    up = np.array([0.0, 0.0, 1.0])
    assert surrounds(ring, np.array([0.0, 0.0, 0.05]), up) is expected
    strip = np.c_[rng.uniform(0.02, 0.4, 400), rng.uniform(-0.03, 0.03, 400), rng.uniform(-0.3, 0, 400)]
    assert surrounds(strip, np.zeros(3), up) is False
    # the same across any up: rotate everything
    q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    assert surrounds(ring @ q.T, np.array([0.0, 0.0, 0.05]) @ q.T, up @ q.T) is expected
