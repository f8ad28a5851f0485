"""Curved rows (layout row_bend_m) and field plots made in tiles (laiflow.synth.field)."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.cloud import PointClass
from laiflow.errors import UsageError
from laiflow.synth import make_scene
from laiflow.synth.field import make_field
from laiflow.synth.layout import IN_ROW_SPACING_M, ROW_SPACING_M, layout_positions, layout_slots

NO_JITTER = {"along_jitter_m": 0.0, "across_jitter_m": 0.0}


def test_straight_rows_unchanged_by_a_zero_bend():
    slots = layout_slots("grid", rows=3, plants_per_row=7)
    a = layout_positions(slots, rng=5)
    b = layout_positions(slots, rng=5, row_bend_m=0.0)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("bend", [0.3, -0.3])
def test_curved_rows_are_concentric_arcs_with_the_sagitta_asked(bend):
    rows, per_row = 4, 21
    slots = layout_slots("grid", rows=rows, plants_per_row=per_row)
    xy = layout_positions(slots, rng=0, row_bend_m=bend, **NO_JITTER).reshape(rows, per_row, 2)
    r0 = xy[0]
    # row 0: its middle plant stands `bend` off the chord through its end plants, on the side of the sign
    chord_y = 0.5 * (r0[0, 1] + r0[-1, 1])
    assert chord_y - r0[per_row // 2, 1] == pytest.approx(bend, abs=1e-9)
    # every row keeps the in-row spacing along its arc (consecutive chords of a gentle arc: within 0.1 mm)
    steps = np.linalg.norm(np.diff(xy, axis=1), axis=2)
    assert np.allclose(steps, IN_ROW_SPACING_M, atol=1e-4)
    # one centre for all rows, radii one row spacing apart
    mid = xy[:, per_row // 2]
    centre = np.array([mid[0, 0], mid[0, 1] + np.sign(bend) * _radius(r0)])
    radii = np.linalg.norm(xy - centre, axis=2)
    assert np.allclose(radii.std(axis=1), 0.0, atol=1e-9)
    assert np.allclose(np.abs(np.diff(radii[:, 0])), ROW_SPACING_M, atol=1e-9)


def _radius(row):
    """The radius of the circle through a row's first, middle and last plant."""
    a, b, c = row[0], row[len(row) // 2], row[-1]
    ab, bc, ca = np.linalg.norm(a - b), np.linalg.norm(b - c), np.linalg.norm(c - a)
    area2 = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    return ab * bc * ca / (2.0 * area2)


def test_bends_that_cannot_be_laid_out_are_usage_errors():
    slots = layout_slots("grid", rows=2, plants_per_row=6)
    with pytest.raises(UsageError, match=r"too much for a 1\.00 m row"):
        layout_positions(slots, row_bend_m=0.5)
    with pytest.raises(UsageError, match="at least two plants"):
        layout_positions(layout_slots("row", n_plants=1), row_bend_m=0.1)
    with pytest.raises(UsageError, match="around the arcs' centre"):
        layout_positions(layout_slots("grid", rows=8, plants_per_row=6), row_bend_m=0.25)


def test_make_scene_curves_its_rows():
    sc = make_scene(layout="row", n_plants=5, seed=2, density=0.05, row_bend_m=0.1, transform=False)
    base = np.array([p["base_m"] for p in sc.truth["plants"]])[:, :2]
    # the middle plant stands ~0.1 m off the chord of the end plants (jitter: +-1.5 cm across, +-3 cm along)
    assert 0.5 * (base[0, 1] + base[-1, 1]) - base[2, 1] == pytest.approx(0.1, abs=0.035)
    assert sc.truth["params"]["row_bend_m"] == 0.1


def test_make_scene_positions_must_fit_the_layout():
    with pytest.raises(UsageError, match=r"positions_m must be \(3, 2\)"):
        make_scene(layout="row", n_plants=3, positions_m=np.zeros((2, 2)))


def test_a_field_in_tiles_has_every_plant_once_and_its_soil_once():
    f = make_field(rows=2, plants_per_row=4, tile_plants=2, seed=3, density=0.05, row_bend_m=0.05)
    t = f.truth
    assert t["n_tiles"] == 2 and [p["id"] for p in t["plants"]] == list(range(8))
    assert [p["tile"] for p in t["plants"]] == [0, 0, 1, 1, 0, 0, 1, 1]
    assert t["plot"]["ground_area_m2"] == pytest.approx(8 * ROW_SPACING_M * IN_ROW_SPACING_M)
    assert t["plot"]["lai_ground"] == pytest.approx(t["total_leaf_area_m2"] / t["plot"]["ground_area_m2"])
    lid, pid = f.labels["leaf_id"], f.labels["plant_id"]
    assert len(lid) == len(f.cloud) == t["n_points"]
    assert sorted(np.unique(lid[lid >= 0])) == [leaf["id"] for leaf in t["leaves"]]
    owner = {leaf["id"]: leaf["plant_id"] for leaf in t["leaves"]}
    on_leaf = lid >= 0
    assert np.array_equal(pid[on_leaf], np.vectorize(owner.get)(lid[on_leaf]))
    # soil points lie nearest a plant of the tile that made them: soil between two tiles is not doubled,
    # so the soil point density at the seam is that inside a tile (within sampling noise)
    soil = f.cloud.input_points[f.labels["cls"] == PointClass.GROUND]
    seam_x = 0.5 * (t["plants"][1]["base_m"][0] + t["plants"][2]["base_m"][0])
    near = np.abs(soil[:, 0] - seam_x) < 0.1
    inside = np.abs(soil[:, 0] - t["plants"][0]["base_m"][0]) < 0.1
    assert near.sum() < 1.6 * inside.sum()


def test_make_field_refuses_what_it_sets_itself():
    with pytest.raises(UsageError, match="make_field sets layout, transform itself"):
        make_field(layout="grid", transform=True)
