"""The whorl: rolled and cupped top leaves in the stem column are leaves, flagged ``whorl`` (issue 28, item 2)."""

from __future__ import annotations

import numpy as np
import pytest

import laiflow
from laiflow.geometry.plants.whorl import column_leaves, leaf_base_heights, whorl_pieces
from laiflow.synth import load_truth, write_scene
from laiflow.synth.families import family_scenes

Z = np.array([0.0, 0.0, 1.0])
SPACING = 0.004


def _tube(radius, z0, z1, rng):
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, SPACING / radius), np.arange(z0, z1, SPACING))
    pts = np.c_[radius * np.cos(a.ravel()), radius * np.sin(a.ravel()), z.ravel()]
    return pts + rng.normal(0, SPACING / 4, pts.shape)


def _blade(h0, azimuth, rng, *, length=0.45):
    s, w = np.meshgrid(np.arange(0.012, length, SPACING), np.arange(-0.03, 0.03, SPACING))
    x = s.ravel() * np.cos(azimuth) - w.ravel() * np.sin(azimuth)
    y = s.ravel() * np.sin(azimuth) + w.ravel() * np.cos(azimuth)
    pts = np.c_[x, y, h0 + 0.5 * s.ravel() - 1.6 * s.ravel() ** 2]  # rises, arches over, falls
    return pts + rng.normal(0, SPACING / 4, pts.shape)


def _plant(rng, *, rolled_top: float):
    """A 1.2 cm stem to 0.6 m with three blades at 0.2/0.35/0.5 m, and a rolled leaf 2 cm wide up to `rolled_top`."""
    stem = _tube(0.012, 0.0, 0.52, rng)
    blades = [_blade(h, np.pi * k, rng) for k, h in enumerate((0.2, 0.35, 0.5))]
    rolled = _tube(0.01, 0.52, rolled_top, rng) if rolled_top > 0.52 else np.empty((0, 3))
    pts = np.vstack([stem, *blades, rolled])
    is_stem = np.r_[np.ones(len(stem), bool), np.zeros(sum(map(len, blades)), bool), np.ones(len(rolled), bool)]
    leaf = np.r_[np.full(len(stem), -1), *[np.full(len(b), k) for k, b in enumerate(blades)], np.full(len(rolled), -1)]
    return pts, is_stem, leaf, len(rolled)


def test_the_base_of_an_arching_leaf_is_its_collar_not_its_lowest_point():
    rng = np.random.default_rng(0)
    blade = _blade(0.35, 0.0, rng)
    assert blade[:, 2].min() < 0.30  # the tip hangs below the collar
    base = leaf_base_heights(blade, blade[:, 2], np.zeros(len(blade), int), np.zeros(3), Z)[0]
    assert base == pytest.approx(0.35 + 0.5 * 0.012, abs=0.01)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_rolled_leaf_standing_in_the_column_above_the_top_collar_is_a_whorl_leaf(seed):
    rng = np.random.default_rng(seed)
    pts, is_stem, leaf, n_rolled = _plant(rng, rolled_top=0.75)
    pieces, column, stacked = whorl_pieces(pts, pts[:, 2], is_stem, leaf, Z, touch=3 * SPACING)
    assert len(pieces) == 1 and not column and not stacked
    got = pieces[0]
    assert np.all(pts[got, 2] > 0.5)  # nothing of the stem below the highest collar
    assert len(got) >= n_rolled  # the whole rolled leaf (and the stem's last 2 cm inside it)
    assert len(got) <= n_rolled + 0.1 * n_rolled


@pytest.mark.parametrize("seed", [0, 1])
def test_a_stem_tip_a_few_centimetres_above_the_top_collar_stays_stem(seed):
    rng = np.random.default_rng(seed)
    pts, is_stem, leaf, n_rolled = _plant(rng, rolled_top=0.0)
    assert n_rolled == 0
    pieces, column, _ = whorl_pieces(pts, pts[:, 2], is_stem, leaf, Z, touch=3 * SPACING)
    assert pieces == [] and column == set()


def test_an_erect_leaf_in_the_column_does_not_end_the_stalk_and_its_lower_half_joins_it():
    """Segmentation found the upper half of the rolled leaf: its lower half (labelled stem) joins it."""
    rng = np.random.default_rng(2)
    pts, is_stem, leaf, _ = _plant(rng, rolled_top=0.80)
    upper = (pts[:, 2] > 0.66) & is_stem
    is_stem, leaf = is_stem & ~upper, np.where(upper, 7, leaf)
    assert column_leaves(
        pts[leaf >= 0], pts[leaf >= 0, 2], leaf[leaf >= 0], np.zeros(3), Z, {0: 0.2, 1: 0.35, 2: 0.5, 7: 0.66}
    ) == {7}
    pieces, column, stacked = whorl_pieces(pts, pts[:, 2], is_stem, leaf, Z, touch=3 * SPACING)
    assert column == {7} and len(pieces) == 1 and stacked == {0: 7}
    assert pts[pieces[0], 2].min() > 0.5


@pytest.fixture(scope="module")
def whorl_run(tmp_path_factory):
    spec = next(s for s in family_scenes("test-shape") if s.name == "whorl-exp2-s1004")
    path = tmp_path_factory.mktemp("whorl") / "whorl.ply"
    write_scene(spec.make(), path)
    truth, labels = load_truth(path)
    result = laiflow.run(path, plant_height=float(truth["tallest_plant_height_m"]), progress=False)
    return result, truth, labels


def test_whorl_leaves_of_a_synthetic_scene_are_found_and_flagged(whorl_run):
    from laiflow.evaluate import compare_with_truth

    result, truth, labels = whorl_run
    cmp = compare_with_truth(result, truth, labels)
    whorl_true = {lf["id"] for lf in truth["leaves"] if lf["whorl"]}
    assert len(whorl_true) == 3
    matched = {int(m["true"]): int(m["pred"]) for m in cmp["matches"] if m["iou"] >= 0.5}
    assert whorl_true <= set(matched)  # every rolled or cupped leaf is a leaf
    flagged = {int(lf["id"]) for lf in result.data["leaves"] if "whorl" in lf["flags"]}
    assert {matched[t] for t in whorl_true} <= flagged
    blades = {matched[lf["id"]] for lf in truth["leaves"] if not lf["whorl"] and lf["id"] in matched}
    assert not blades & flagged  # no unfolded leaf is called whorl
