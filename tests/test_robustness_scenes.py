"""Odd values and odd scenes: a correct answer or one clear line, never a traceback (issue #8).

One-plant synthetic scenes (~15 k points, metric, z up, ``transform=False``) are shared
through module fixtures; each case changes one thing and compares with the plain run or
with the exact truth.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import laiflow
from laiflow.cli import main
from laiflow.cloud import PointClass
from laiflow.errors import InputError, LaiflowError, StageError
from laiflow.flow.runner import PRECISION_FAIL_SPACINGS, PRECISION_WARN_SPACINGS
from laiflow.geometry._core.spacing import point_spacing
from laiflow.synth import make_scene
from laiflow.synth.primitives import maize_blade
from laiflow.testing.shapes import flower_pot, in_a_pot


def run(points, *args, **kw):
    return laiflow.run(points, *args, progress=False, **kw)


def codes(result) -> list[str]:
    return [w["code"] for w in result.warnings]


@pytest.fixture(scope="module")
def plant():
    """(metric points, labels, truth, plain result) of one V-stage plant on soil."""
    s = make_scene(layout="row", n_plants=1, seed=3, density=0.1, transform=False)
    pts = s.cloud.input_points
    h = float(s.truth["tallest_plant_height_m"])
    return pts, s.labels, s.truth, run(pts, plant_height=h)


def write_ply(path: Path, points: np.ndarray, dtype: str) -> Path:
    """Binary PLY with x, y, z stored as ``dtype`` ("<f4" float or "<f8" double)."""
    t = {"<f4": "float", "<f8": "double"}[dtype]
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n"
        + "".join(f"property {t} {c}\n" for c in "xyz")
        + "end_header\n"
    )
    path.write_bytes(head.encode() + np.ascontiguousarray(points, dtype=dtype).tobytes())
    return path


# ---------------------------------------------------------------- values


def test_plain_run_is_close_to_truth(plant):
    """The reference every case below compares with (a failing reference would hide nothing)."""
    _, _, truth, res = plant
    assert res.data["n_leaves"] == len(truth["leaves"])
    assert res.leaf_area_m2 == pytest.approx(truth["total_leaf_area_m2"], rel=0.08)
    assert res.warnings == []


def test_nan_and_inf_rows_are_dropped_counted_and_never_propagated(plant, tmp_path):
    pts, _, truth, ref = plant
    bad = pts.copy()
    rows = np.random.default_rng(7).choice(len(pts), size=300, replace=False)
    bad[rows[:100], 0] = np.nan
    bad[rows[100:200], 1] = np.inf
    bad[rows[200:], 2] = -np.inf
    res = run(write_ply(tmp_path / "nan.ply", bad, "<f8"), plant_height=truth["tallest_plant_height_m"])
    assert res.data["input"]["n_dropped_nonfinite"] == 300
    assert res.data["input"]["n_points"] == len(pts) - 300
    assert res.data["input"]["n_input_rows"] == len(pts)
    dropped = [w for w in res.warnings if w["code"] == "points_dropped"]
    assert len(dropped) == 1 and dropped[0]["stage"] == "read" and "300" in dropped[0]["message"]
    json.dumps(res.data, allow_nan=False)  # no NaN/Inf anywhere in result.json
    assert np.isfinite(res.cloud.points).all()
    keep = np.setdiff1d(np.arange(len(pts)), rows)
    np.testing.assert_array_equal(res.cloud.row_index, keep)
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.05)  # 2 % of the points fewer


def test_every_point_twice_gives_the_same_areas(plant):
    pts, _, truth, ref = plant
    res = run(np.repeat(pts, 2, axis=0), plant_height=truth["tallest_plant_height_m"])
    assert res.data["n_leaves"] == ref.data["n_leaves"]
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.03)


def _degenerate(kind: str) -> np.ndarray:
    rng = np.random.default_rng(4)
    u = rng.random((4000, 3))
    return {
        "plane": np.c_[u[:, :2], np.zeros(4000)],
        "tilted plane": np.c_[u[:, :2], u[:, 0] * 0.3 + 2.0],
        "line": np.c_[u[:, 0], np.zeros(4000), np.zeros(4000)],
        "vertical line": np.c_[np.zeros(4000), np.zeros(4000), u[:, 0]],
        "one location": np.ones((1000, 3)),
        "no points": np.zeros((0, 3)),
        "one point": u[:1],
        "20 points": u[:20],
        "100 points": u[:100],
    }[kind]


DEGENERATE = [
    ("plane", "only 0 plant points above the soil"),
    ("tilted plane", "only 0 plant points above the soil"),
    ("line", "plants have no height"),
    ("vertical line", "plant"),
    ("one location", "sit at only 1 distinct location"),
    ("no points", "only 0 points left, at least 50"),
    ("one point", "only 1 points left, at least 50"),
    ("20 points", "only 20 points left, at least 50"),
    ("100 points", "at least 10 are needed"),
]


@pytest.mark.parametrize("kind, fragment", DEGENERATE, ids=[c[0] for c in DEGENERATE])
def test_degenerate_clouds_are_one_clear_line(kind, fragment):
    with pytest.raises(LaiflowError) as exc:
        run(_degenerate(kind))
    assert not isinstance(exc.value, laiflow.errors.StageFailure)  # a user error (exit 2), not a crash
    text = str(exc.value)
    assert "\n" not in text and fragment in text, text


# ------------------------------------------------- large coordinates and float32 files

UTM = np.array([512_345.0, 5_012_345.0, 231.0])


def test_utm_double_file_gives_the_areas_of_the_origin_cloud(plant, tmp_path):
    pts, _, truth, ref = plant
    res = run(write_ply(tmp_path / "utm64.ply", pts + UTM, "<f8"), plant_height=truth["tallest_plant_height_m"])
    assert res.data["input"]["offset"][1] > 5e6
    assert "coordinate_precision" not in codes(res)
    assert res.data["n_leaves"] == ref.data["n_leaves"]
    # A sub-metre translation (the recentring offset is whole units) moves window and
    # sampling decisions by float rounding only: same tolerance as the unit tests below.
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=2e-3)
    base = res.data["plants"][0]["base"]
    assert base[0] > 5e5 and base[1] > 5e6  # reported back in the file's own frame


def test_utm_float32_file_is_refused_naming_file_and_fix(plant, tmp_path, capsys):
    pts, _, truth, _ = plant
    path = write_ply(tmp_path / "utm32.ply", pts + UTM, "<f4")
    with pytest.raises(InputError, match=r"utm32.ply: float32 coordinates .* quantised to 0.5 units"):
        run(path, plant_height=truth["tallest_plant_height_m"])
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "store coordinates as double" in err
    assert not (tmp_path / "o" / "result.json").exists()


@pytest.mark.parametrize("target", [0.25, 0.04])
def test_float32_quantisation_is_warned_about_by_its_size(plant, tmp_path, target):
    """float32 at a magnitude whose step is ``target`` x the spacing: warned above 0.1, silent below."""
    pts, _, truth, ref = plant
    spacing = point_spacing(pts)
    # np.spacing(float32(m)) = 2**(floor(log2 m) - 23): pick the power of two giving ~target
    mag = 2.0 ** (np.floor(np.log2(target * spacing)) + 23)
    step = float(np.spacing(np.float32(mag * 1.5)))
    assert PRECISION_WARN_SPACINGS / 2 < step / spacing < PRECISION_FAIL_SPACINGS or target < 0.1
    res = run(
        write_ply(tmp_path / "f32.ply", pts + [mag * 1.5, 0, 0], "<f4"), plant_height=truth["tallest_plant_height_m"]
    )
    warned = [w for w in res.warnings if w["code"] == "coordinate_precision"]
    assert bool(warned) == (step / spacing > PRECISION_WARN_SPACINGS)
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.05)


# ---------------------------------------------------------------- scenes


def test_no_ground_with_up_is_no_warning_and_still_measures_leaves(plant):
    """A plant-only cloud with --up: nothing to warn about, the base is its stem foot."""
    pts, labels, truth, _ = plant
    res = run(pts[labels["cls"] != 0], plant_height=truth["tallest_plant_height_m"], up="z")
    assert "no_ground" not in codes(res)
    assert res.data["ground_plane"]["found"] is False
    assert res.data["n_leaves"] == len(truth["leaves"])
    assert res.leaf_area_m2 == pytest.approx(truth["total_leaf_area_m2"], rel=0.12)


def test_no_ground_without_up_is_not_fooled_by_the_leaf_plane(plant):
    pts, labels, truth, _ = plant
    res = run(pts[labels["cls"] != 0], plant_height=truth["tallest_plant_height_m"])
    assert res.data["ground_plane"]["found"] is False
    # up from the cloud's shape when the estimate is sure (no warning); else +z, the warning naming --up
    up = res.data["up"]
    assert (up["source"], "no_ground" in codes(res)) in (("estimated", False), ("assumed +z", True))
    assert up["confidence"] == ("sure" if up["source"] == "estimated" else "unsure")
    assert res.leaf_area_m2 == pytest.approx(truth["total_leaf_area_m2"], rel=0.12)


def test_a_potted_plant_s_pot_is_not_taken_for_leaves(plant):
    """Real greenhouse clouds (Label3DMaize) hold the pot: no soil plane passes, the pot became leaves."""
    pts, labels, truth, _ = plant
    cloud, in_pot = in_a_pot(pts, labels["cls"], rng=np.random.default_rng(0))
    h = truth["tallest_plant_height_m"]
    res = run(cloud, plant_height=h, up="z")
    kept = run(cloud, plant_height=h, up="z", overrides=["plants.stems.below_foot_spacing=null"])
    lid, lid_kept = np.asarray(res.cloud.leaf_id), np.asarray(kept.cloud.leaf_id)
    pot_pieces = sum(in_pot[lid_kept == i].mean() > 0.5 for i in np.unique(lid_kept[lid_kept >= 0]))
    assert pot_pieces >= 1  # the old answer: the pot was a leaf, and the plant measured from its bottom
    assert kept.flow_data.scale_m_per_unit < 0.85
    # now: a second pass with the soil at the stem foot, the pot's rim
    assert "pot" in codes(res) and "below_stem_foot" not in codes(res)
    pot_cls = np.asarray(res.cloud.cls)[in_pot]  # the rim soil, the wall and bottom below it
    assert not (in_pot & (lid >= 0)).any() and np.isin(pot_cls, [PointClass.GROUND, PointClass.NOISE]).all()
    assert res.flow_data.scale_m_per_unit == pytest.approx(1.0, abs=0.03)  # the scene is metric
    assert res.leaf_area_m2 == pytest.approx(truth["total_leaf_area_m2"], rel=0.08)
    assert len(truth["leaves"]) - 1 <= res.data["n_leaves"] <= len(truth["leaves"])


def test_a_potted_plant_s_pot_is_ground_without_up_too(plant):
    """No --up and no soil plane (a 12 cm pot, too small a soil disc; +z assumed): the pot surrounds the stem
    foot below it, so it is the pot, not a leaf.

    Before, below the foot meant nothing without a known up and the pot stayed a leaf (as 10 of the 12
    Label3DMaize multi-view pots, 93-99 % of their points in leaves).
    """
    pts, labels, truth, _ = plant
    cls = np.asarray(labels["cls"])
    stem = pts[cls == PointClass.STEM]
    foot_xy = stem[stem[:, 2] < stem[:, 2].min() + 0.02, :2].mean(axis=0)
    cut = pts[cls != PointClass.GROUND]
    pot = flower_pot(
        foot_xy, spacing=point_spacing(cut), rng=np.random.default_rng(0), r_top=0.06, r_bottom=0.05, depth=0.1
    )
    cloud, in_pot = np.vstack([cut, pot]), np.r_[np.zeros(len(cut), bool), np.ones(len(pot), bool)]
    res = run(cloud, plant_height=truth["tallest_plant_height_m"])
    assert res.data["ground_plane"]["found"] is False and res.data["up"]["source"] in ("estimated", "assumed +z")
    assert (np.asarray(res.cloud.leaf_id)[in_pot] >= 0).mean() < 0.02
    assert "below_stem_foot" in codes(res)
    assert len(truth["leaves"]) - 1 <= res.data["n_leaves"] <= len(truth["leaves"])


def test_the_pot_is_a_product_of_plants_stems_not_a_metric(plant):
    """One pass: plants.stems leaves the pot's rim plane on FlowData.pot, which laiflow.run's second pass takes."""
    from laiflow.cloud import Cloud
    from laiflow.flow.context import RunOptions
    from laiflow.flow.data import Pot
    from laiflow.flow.runner import run_flow

    pts, labels, truth, _ = plant
    cloud, in_pot = in_a_pot(pts, labels["cls"], rng=np.random.default_rng(0))
    opts = RunOptions(plant_height_m=truth["tallest_plant_height_m"], up=(0.0, 0.0, 1.0))
    data, _, _ = run_flow(laiflow.load_flow("laiflow"), Cloud.from_input(cloud), opts)
    assert isinstance(data.pot, Pot) and 0.3 * in_pot.sum() < data.pot.n_points <= in_pot.sum()
    assert not [k for k in data.metrics if k.startswith("pot")]
    rim = data.pot.plane.heights(cloud[in_pot])  # the rim through the stem foot, the pot below it
    assert np.median(rim) < 0 and np.quantile(rim, 0.99) < 0.05
    again, _, _ = run_flow(
        laiflow.load_flow("laiflow"), Cloud.from_input(cloud), replace(opts, soil_plane=data.pot.plane.coefficients())
    )
    assert again.pot is None and again.ground.coefficients() == data.pot.plane.coefficients()


def test_a_plant_standing_raised_with_no_pot_wall_seen_is_measured_from_its_foot(plant):
    """A pot on a table whose wall the scan missed (sparse phone scans): no plant point comes near the soil."""
    pts, labels, truth, _ = plant
    cls = np.asarray(labels["cls"])
    soil, rest = pts[cls == PointClass.GROUND], pts[cls != PointClass.GROUND]
    stem = pts[cls == PointClass.STEM]
    foot_xy = stem[stem[:, 2] < stem[:, 2].min() + 0.02, :2].mean(axis=0)
    # the table around the pot's 12 cm footprint; the plant and the pot's soil (9 cm round) 20 cm
    # above it, nothing in between
    r = np.linalg.norm(soil[:, :2] - foot_xy, axis=1)
    cloud = np.vstack([soil[r > 0.12], np.vstack([soil[r < 0.09], rest]) + [0.0, 0.0, 0.2]])
    res = run(cloud, plant_height=truth["tallest_plant_height_m"])
    assert "pot" in codes(res)
    # the old answer: measured from the table, the scale h / (h + 0.2) (0.75 on this plant)
    assert res.flow_data.scale_m_per_unit == pytest.approx(1.0, abs=0.03)  # the scene is metric
    assert res.leaf_area_m2 == pytest.approx(truth["total_leaf_area_m2"], rel=0.08)


LABEL3D = Path(__file__).resolve().parents[2] / "shared" / "data" / "label3dmaize" / "multiview"


@pytest.mark.skipif(not LABEL3D.is_dir(), reason="needs ../shared/data/label3dmaize (not shipped: GPL-3.0 data)")
def test_a_real_potted_plant_s_pot_stays_out_of_its_leaves():
    """xy-v6: the pot is the label below the stem's lowest point; it was one 17 k-point "leaf"."""
    cloud = laiflow.read(LABEL3D / "xy-v6-4k_34857_r.txt")
    label = np.asarray(cloud.fields["label"]).astype(int)
    z = cloud.points[:, 2]
    pot = np.isin(label, [t for t in np.unique(label[label >= 2]) if np.median(z[label == t]) < z[label == 1].min()])
    assert 10_000 < pot.sum() < 20_000
    res = run(cloud, plant_height=0.5, up="z")
    in_leaves = (np.asarray(res.cloud.leaf_id)[pot] >= 0).mean()
    kept = run(cloud, plant_height=0.5, up="z", overrides=["plants.stems.below_foot_spacing=null"])
    assert (np.asarray(kept.cloud.leaf_id)[pot] >= 0).mean() > 0.5 and in_leaves < 0.02
    # said either way: a second pass with the soil at the rim, or the base at the stem foot from the start
    assert {"pot", "below_stem_foot"} & set(codes(res))


@pytest.mark.skipif(not LABEL3D.is_dir(), reason="needs ../shared/data/label3dmaize (not shipped: GPL-3.0 data)")
def test_below_the_stem_foot_needs_a_known_up():
    """A handheld scan lying along y, run without --up (up estimated, not known): "below" means nothing there.

    Before the rule waited for a known up, it took four real leaves of this plant for a pot.
    """
    res = run(LABEL3D.parent / "handheld-scanner" / "v-9-1-l-r.txt", plant_height=0.5)
    assert res.data["up"]["source"] in ("estimated", "assumed +z")
    assert not {"pot", "below_stem_foot"} & set(codes(res))


def test_only_ground_is_one_clear_error(plant):
    pts, labels, truth, _ = plant
    with pytest.raises(StageError, match=r"plant points above the soil left.*that the cloud holds plants"):
        run(pts[labels["cls"] == 0], plant_height=truth["tallest_plant_height_m"])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_single_leaf_area_within_a_few_percent(seed):
    leaf = maize_blade(n_points=3000, rng=seed)
    res = run(leaf.points, up="z")
    assert res.data["n_leaves"] == 1
    assert res.leaf_area_m2 == pytest.approx(leaf.area_m2, rel=0.06)  # measured -3.7 .. -5.4 %


def test_plant_with_no_visible_stem_base(plant):
    pts, labels, truth, ref = plant
    hidden = (labels["cls"] == 1) & (pts[:, 2] < 0.15)  # stem hidden up to 15 cm
    assert hidden.sum() > 50
    res = run(pts[~hidden], plant_height=truth["tallest_plant_height_m"])
    assert res.data["n_plants"] == 1 and res.data["n_leaves"] == ref.data["n_leaves"]
    # measured +5.4 % (hidden up to 15 cm) / +7.4 % (10 cm) over the plain run: the stem just above the
    # hidden base joins the lowest leaf (603 -> 882 points); see docs/robustness.md
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.12)


def test_plants_across_touching_rows_are_counted():
    g = make_scene(layout="grid", rows=2, plants_per_row=2, seed=5, density=0.1, transform=False)
    res = run(g.cloud.input_points, plant_height=g.truth["tallest_plant_height_m"])
    assert res.data["n_plants"] == 4
    # measured +10.4 % (+9.1 % with other wheels and CPU, same code; +4.7 % before the plants' bend-stretched
    # share-out, -2.6 % earlier, +16 % before the second SKF round and the width-based merge). At this density
    # (0.1) one mixed leaf swings the total by points: over seeds 3-8 mean |error| 6.3 % before the share-out,
    # 6.6 % with it; see docs/robustness.md
    assert res.leaf_area_m2 == pytest.approx(g.truth["total_leaf_area_m2"], rel=0.12)


@pytest.fixture(scope="module")
def metres(plant):
    return run(plant[0], scale=1.0)


@pytest.mark.parametrize("unit, m_per_unit", [("mm", 0.001), ("ft", 0.3048)])
def test_other_units_with_scale_give_the_metre_areas(plant, metres, unit, m_per_unit):
    pts, _, _, _ = plant
    res = run(pts / m_per_unit, scale=m_per_unit)
    assert res.data["n_leaves"] == metres.data["n_leaves"] > 0
    # equivariant up to float rounding of pts / m_per_unit: measured 6e-6, then 6e-4 after the
    # cell-based clustering and sampled ground refit (a discrete decision flips on rounding)
    assert res.leaf_area_m2 == pytest.approx(metres.leaf_area_m2, rel=2e-3)
    assert res.data["scale_source"] == "--scale"


SCALE_ONLY = {
    "laiflow": 1,
    "name": "scale-only",
    "stages": [{"type": "ground.ransac_plane"}, {"type": "scale.plant_height"}],
}


@pytest.mark.parametrize("height", [25.0, 0.02])
def test_wild_plant_height_warns_with_the_implied_scale(plant, height):
    pts, _, truth, _ = plant
    res = run(pts, SCALE_ONLY, plant_height=height)
    msgs = [w["message"] for w in res.warnings if w["code"] == "scale_implausible"]
    implied = height / truth["tallest_plant_height_m"]
    found = [float(x) for m in msgs for x in re.findall(r"implied scale ([0-9.e+-]+) m/unit", m)]
    assert found and found[0] == pytest.approx(implied, rel=0.01), msgs  # the input is in metres: s = h / h_true


ROTATIONS = {
    "-z": np.diag([1.0, -1.0, -1.0]),  # upside down
    "x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),  # z -> x
    "-y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # z -> -y
}


@pytest.mark.parametrize("up", list(ROTATIONS))
def test_rotated_cloud_with_up_gives_the_same_areas(plant, up):
    pts, _, truth, ref = plant
    r = ROTATIONS[up]
    np.testing.assert_allclose(r @ [0, 0, 1], laiflow.api.parse_up(up), atol=1e-12)
    res = run(pts @ r.T, plant_height=truth["tallest_plant_height_m"], up=up)
    assert res.data["n_leaves"] == ref.data["n_leaves"]
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.02)


def test_sparse_phone_scan_two_thousand_points_per_plant():
    s = make_scene(layout="row", n_plants=2, seed=4, density=0.085)
    per_plant = (s.labels["cls"] != 0).sum() / 2
    assert 1500 < per_plant < 2600
    res = run(s.cloud.input_points, plant_height=s.truth["tallest_plant_height_m"])
    assert res.data["n_plants"] == 2
    # measured +10.5 % (+13.6 % before the filled-chord merge): one leaf holding parts of two grew
    # 0.0104 -> 0.0134 m2 with the plants' bend-stretched share-out (+11.4 % before it, +10.3 % before the
    # stem-top trim, +8.2 % with leaf bases joined within one bin width)
    assert res.leaf_area_m2 == pytest.approx(s.truth["total_leaf_area_m2"], rel=0.15)


@pytest.mark.slow
def test_dense_cloud():
    s = make_scene(layout="row", n_plants=1, seed=3, density=1.5, transform=False)
    assert len(s.cloud) > 200_000
    res = run(s.cloud.input_points, plant_height=s.truth["tallest_plant_height_m"])
    assert res.data["n_leaves"] == len(s.truth["leaves"])
    assert res.leaf_area_m2 == pytest.approx(s.truth["total_leaf_area_m2"], rel=0.1)  # measured +8 %


def test_tiny_plant_height_is_one_line_naming_the_scale(plant):
    """A plant height 35 x too small: no cluster is large enough, and the error says to check the scale."""
    with pytest.raises(StageError, match="check the scale"):
        run(plant[0], plant_height=0.02)
