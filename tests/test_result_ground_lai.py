"""LAI per ground area from the plot itself, not from the number of stems found (issue 29, item 2).

A 3 x 5 grid plot (synthetic, exact truth: ``truth["plot"]``) run with and without the planting
geometry, and again with one plant of a row taken out: the ground area is the plot's, so it
stays; the planting geometry's plant count is compared with the stems found.
"""

from __future__ import annotations

import numpy as np
import pytest

import laiflow
from laiflow.cloud import Cloud
from laiflow.geometry.plot import find_rows, plot_ground_area
from laiflow.synth import make_scene
from laiflow.synth.layout import layout_positions, layout_slots

ROWS, PER_ROW = 3, 5


def run(cloud, **kw):
    return laiflow.run(cloud, progress=False, **kw)


@pytest.fixture(scope="module")
def plot():
    return make_scene(layout="grid", rows=ROWS, plants_per_row=PER_ROW, seed=0)


@pytest.fixture(scope="module")
def geometry(plot):
    t = plot.truth
    return {"row_spacing": t["row_spacing_m"], "plant_spacing": t["in_row_spacing_m"]}


@pytest.fixture(scope="module")
def with_geometry(plot, geometry):
    return run(plot.cloud, plant_height=plot.truth["tallest_plant_height_m"], **geometry)


@pytest.fixture(scope="module")
def without_geometry(plot):
    return run(plot.cloud, plant_height=plot.truth["tallest_plant_height_m"])


@pytest.fixture(scope="module")
def one_removed(plot, geometry):
    """The middle plant of the first row taken out (its points; the soil under it stays)."""
    keep = plot.labels["plant_id"] != PER_ROW // 2
    cloud = Cloud.from_input(plot.cloud.input_points[keep], colors=plot.cloud.colors[keep])
    return run(cloud, plant_height=plot.truth["tallest_plant_height_m"], **geometry)


def test_the_truth_holds_the_plot(plot):
    p, t = plot.truth["plot"], plot.truth
    assert (p["rows"], p["plants_per_row"], p["n_slots"]) == (ROWS, PER_ROW, ROWS * PER_ROW)
    assert p["ground_area_m2"] == pytest.approx(ROWS * PER_ROW * t["row_spacing_m"] * t["in_row_spacing_m"])
    assert p["lai_ground"] == pytest.approx(t["total_leaf_area_m2"] / p["ground_area_m2"])


@pytest.mark.parametrize("case", ["with_geometry", "without_geometry"])
def test_ground_area_is_the_plot_s_within_5_percent(plot, case, request):
    res = request.getfixturevalue(case)
    d, truth = res.data, plot.truth["plot"]
    assert d["n_plants"] == ROWS * PER_ROW  # what the areas below rest on
    source = {"with_geometry": "rows_given_spacing", "without_geometry": "rows_measured_spacing"}[case]
    assert d["ground_area_source"] == source
    assert d["ground_area_m2"] == pytest.approx(truth["ground_area_m2"], rel=0.05)
    assert d["lai_ground"] == pytest.approx(d["leaf_area_m2"] / d["ground_area_m2"], rel=1e-4)
    # the ground LAI's error is the leaf area's (the estimator's), not the ground area's
    lai_error = d["lai_ground"] / truth["lai_ground"] - 1
    leaf_error = d["leaf_area_m2"] / plot.truth["total_leaf_area_m2"] - 1
    assert abs(lai_error - leaf_error) < 0.05
    assert d["paper_lai_ratio"] == d["lai"] and d["paper_lai_ratio"] > 1.0
    rows = d["rows"]
    assert rows["n_rows"] == ROWS and [r["n_plants"] for r in rows["rows"]] == [PER_ROW] * ROWS
    assert rows["row_spacing_m"] == pytest.approx(plot.truth["row_spacing_m"], rel=0.05)
    assert rows["plant_spacing_m"] == pytest.approx(plot.truth["in_row_spacing_m"], rel=0.1)
    assert sorted(i for r in rows["rows"] for i in r["plants"]) == [p["id"] for p in d["plants"]]


def test_the_planting_geometry_is_checked_not_multiplied(with_geometry):
    d = with_geometry.data
    assert d["implied_plants"] == ROWS * PER_ROW
    assert "plant_count_mismatch" not in [w["code"] for w in d["warnings"]]


def test_removing_a_plant_keeps_the_ground_area_and_warns_of_the_gap(with_geometry, one_removed, geometry):
    full, less = with_geometry.data, one_removed.data
    assert less["n_plants"] == ROWS * PER_ROW - 1
    assert less["ground_area_m2"] == pytest.approx(full["ground_area_m2"], rel=0.01)
    # the LAI falls with the leaf area taken out, not with the count (it was: count x spacings)
    assert less["lai_ground"] == pytest.approx(full["lai_ground"] * less["leaf_area_m2"] / full["leaf_area_m2"], 0.01)
    assert less["lai_ground"] < full["lai_ground"]
    (msg,) = [w["message"] for w in less["warnings"] if w["code"] == "plant_count_mismatch"]
    assert msg == (
        f"--row-spacing {geometry['row_spacing']:g} m and --plant-spacing {geometry['plant_spacing']:g} m imply "
        f"15 plants on the plot's {less['ground_area_m2']:.4g} m2 (rows_given_spacing), but 14 stems were found: gaps "
        "in the rows, or stems missed or split (see plants.csv and rows in result.json); the LAI per ground area "
        "uses the plot's area, not the stems found x the spacings: check the spacings, or give --ground-area"
    )
    first = less["rows"]["rows"]
    assert sorted(r["n_missing"] for r in first) == [0, 0, 1]


def test_ground_area_option_wins_and_is_said():
    rows = find_rows(np.c_[np.arange(4) * 0.2, np.zeros(4)])
    g = plot_ground_area(rows, None, ground_area_m2=45.0)
    assert (g.area_m2, g.source, g.implied_plants) == (45.0, "ground_area_option", None)
    g = plot_ground_area(rows, None, ground_area_m2=0.5, row_spacing_m=0.5, plant_spacing_m=0.2)
    assert (g.area_m2, g.source, g.implied_plants) == (0.5, "ground_area_option", pytest.approx(5.0))


@pytest.mark.parametrize(
    ("layout", "kw"), [("exp4", {}), ("exp5", {}), ("exp6", {}), ("grid", {"rows": 4, "plants_per_row": 9})]
)
def test_rows_of_the_tune_layouts_give_their_ground_area(layout, kw):
    """Stem positions of the layouts (jittered as the scenes are), in any direction, with the geometry given."""
    slots = layout_slots(layout, **kw)
    rows_n, per_row = max(s[0] for s in slots) + 1, max(s[1] for s in slots) + 1
    for seed in range(5):
        xy = layout_positions(slots, rng=seed)
        th = np.deg2rad(17.0 + 40 * seed)
        xy = xy @ np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
        rows = find_rows(xy, row_spacing_m=0.5588, plant_spacing_m=0.2)
        g = plot_ground_area(rows, None, row_spacing_m=0.5588, plant_spacing_m=0.2)
        assert len(rows.rows) == rows_n
        assert g.area_m2 == pytest.approx(rows_n * per_row * 0.5588 * 0.2, rel=0.05)
        assert g.implied_plants == rows_n * per_row  # exp5's gap is ground: 6 slots, 5 plants
        assert sum(r.n_missing for r in rows.rows) == rows_n * per_row - len(slots)


def test_one_row_without_a_row_spacing_falls_back_to_the_soil_s_extent():
    xy = np.c_[np.arange(6) * 0.2, np.zeros(6)]
    soil = np.array([[-0.5, -0.5], [1.5, -0.5], [1.5, 0.5], [-0.5, 0.5], [0.3, 0.1]])
    g = plot_ground_area(find_rows(xy), soil)
    assert (g.source, g.area_m2) == ("soil_hull", pytest.approx(2.0))
    assert plot_ground_area(find_rows(xy), None) is None


@pytest.mark.parametrize("seed", range(5))
def test_two_plants_in_two_rows_are_two_rows_with_the_geometry(seed):
    """exp2: each plant in its own row, the two nearest each other across the rows."""
    xy = layout_positions(layout_slots("exp2"), rng=seed, row_shift_m=0.1 * seed)
    rows = find_rows(xy, row_spacing_m=0.5588, plant_spacing_m=0.2)
    g = plot_ground_area(rows, None, row_spacing_m=0.5588, plant_spacing_m=0.2)
    assert [len(r.stems) for r in rows.rows] == [1, 1] and g.implied_plants == 2
    assert g.area_m2 == pytest.approx(2 * 0.5588 * 0.2)


def test_a_row_with_a_gap_stays_one_row_with_wide_plant_spacing():
    """Plants 0.9 m apart in rows 1.15 m apart (the field of issue 29): a gap is a gap, not a row turned."""
    xy = np.c_[np.array([0.0, 0.9, 2.7, 3.6]), np.zeros(4)]
    rows = find_rows(xy, row_spacing_m=1.15, plant_spacing_m=0.9)
    g = plot_ground_area(rows, None, row_spacing_m=1.15, plant_spacing_m=0.9)
    assert len(rows.rows) == 1 and rows.rows[0].n_missing == 1 and g.implied_plants == 5


@pytest.mark.parametrize("bend", [0.5, -0.3, 1.0])
@pytest.mark.parametrize("given", [False, True])
def test_curved_rows_are_found_and_give_their_ground_area(bend, given):
    """Rows on concentric arcs (laiflow.synth.layout row_bend_m), 4 x 50 plants, 9.8 m long, in any direction."""
    slots = layout_slots("grid", rows=4, plants_per_row=50)
    for seed in range(3):
        xy = layout_positions(slots, rng=seed, row_bend_m=bend)
        th = np.deg2rad(23.0 + 50 * seed)
        xy = xy @ np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
        kw = {"row_spacing_m": 0.5588, "plant_spacing_m": 0.2} if given else {}
        rows = find_rows(xy, **kw)
        assert sorted(len(r.stems) for r in rows.rows) == [50, 50, 50, 50]
        # each row one arc: its stems in order along it, one plant spacing apart (no gaps counted)
        for r in rows.rows:
            steps = np.linalg.norm(np.diff(xy[r.stems], axis=0), axis=1)
            assert steps.max() < 0.3 and r.n_missing == 0
            assert r.span_m == pytest.approx(49 * 0.2, abs=0.1)  # the arc's length, not its chord's
        g = plot_ground_area(rows, None, **kw)
        assert g.area_m2 == pytest.approx(200 * 0.5588 * 0.2, rel=0.02)
        assert g.source == ("rows_given_spacing" if given else "rows_measured_spacing")


def test_straight_rows_do_not_take_the_curved_cut():
    """A row narrower across than the split is cut as before: along-row positions are projections."""
    xy = layout_positions(layout_slots("grid", rows=3, plants_per_row=9), rng=4)
    rows = find_rows(xy)
    d = rows.direction
    for r in rows.rows:
        assert r.along_m == [float(x) for x in xy[r.stems] @ d]
