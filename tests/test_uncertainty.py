"""uncertainty.split_half and laiflow.geometry.area.interval: an interval for every leaf's area."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.area.interval import FLAGGED_FACTOR, leaf_area_interval, relative_sigma, split_halves


def test_split_halves_are_disjoint_and_cover_every_point():
    a, b = split_halves(11, rng=np.random.default_rng(0))
    assert (len(a), len(b)) == (5, 6)
    assert sorted(np.r_[a, b].tolist()) == list(range(11))


def test_sigma_is_the_scaled_spread_and_density_shift():
    # halves 0.9 and 1.1 of the whole: spread 0.1, no density shift
    assert relative_sigma(1.0, 0.9, 1.1, scale=1.0) == pytest.approx(0.1)
    # halves both 0.9: no spread, density shift -0.1
    assert relative_sigma(1.0, 0.9, 0.9, scale=1.0) == pytest.approx(0.1)
    assert relative_sigma(1.0, 0.9, 1.1, scale=0.5) == pytest.approx(0.05)
    assert np.isnan(relative_sigma(1.0, float("nan"), 1.0))
    assert np.isnan(relative_sigma(0.0, 1.0, 1.0))


def test_interval_width_follows_the_level_and_flags():
    lo80, hi80 = leaf_area_interval(1.0, 0.1, level=0.8)
    assert (lo80, hi80) == pytest.approx((1 - 0.128155, 1 + 0.128155), abs=1e-5)
    lo95, hi95 = leaf_area_interval(1.0, 0.1, level=0.95)
    assert lo95 < lo80 and hi95 > hi80
    _flo, fhi = leaf_area_interval(1.0, 0.1, level=0.8, flagged=True)
    assert fhi - 1 == pytest.approx(FLAGGED_FACTOR * (hi80 - 1))
    assert leaf_area_interval(1.0, 2.0, level=0.8)[0] == 0.0  # never negative
    with pytest.raises(ValueError, match="level must be in"):
        leaf_area_interval(1.0, 0.1, level=1.0)


@pytest.fixture(scope="module")
def interval_run(tmp_path_factory):
    import yaml

    import laiflow
    from laiflow.flow.spec import builtin_flows
    from laiflow.synth import load_truth, make_scene, write_scene

    path = tmp_path_factory.mktemp("unc") / "exp1.ply"
    write_scene(make_scene(layout="exp1", seed=0, density=0.5), path)
    truth, _ = load_truth(path)
    res2 = laiflow.run(path, plant_height=truth["tallest_plant_height_m"], progress=False)  # the default flow
    flow = yaml.safe_load(builtin_flows()["laiflow"].read_text())
    assert flow["stages"][-1] == {"type": "uncertainty.split_half"}
    flow["stages"] = flow["stages"][:-1]
    res = laiflow.run(path, flow, plant_height=truth["tallest_plant_height_m"], progress=False)
    return res, res2, tmp_path_factory.mktemp("out")


def test_every_leaf_plant_and_the_scene_get_bounds_around_their_area(interval_run):
    plain, res, _ = interval_run
    d = res.data
    assert d["leaf_area_m2"] == plain.data["leaf_area_m2"]  # the halves leave the answer alone
    for lf in d["leaves"]:
        assert lf["area_lo_m2"] <= lf["area_m2"] <= lf["area_hi_m2"]
    for p in d["plants"]:
        own = [lf for lf in d["leaves"] if lf["plant_id"] == p["id"]]
        assert p["leaf_area_lo_m2"] == pytest.approx(sum(lf["area_lo_m2"] for lf in own), rel=1e-5)
    lo, hi = d["leaf_area_interval_m2"]
    assert lo <= d["leaf_area_m2"] <= hi
    lai_lo, lai_hi = d["lai_interval"]
    assert lai_lo <= d["lai"] <= lai_hi
    assert d["interval_level"] == 0.8
    # without the stage the fields are there, empty
    assert plain.data["leaf_area_interval_m2"] is None
    assert all(lf["area_lo_m2"] is None for lf in plain.data["leaves"])


def test_the_summary_gives_the_scene_interval(interval_run):
    _, res, _ = interval_run
    lo, hi = res.data["leaf_area_interval_m2"]
    assert f"; 80 % interval {lo:.4f}-{hi:.4f})" in res.table()


def test_bounds_land_in_leaves_csv(interval_run):
    _, res, out = interval_run
    res.write(out)
    head, first = (out / "leaves.csv").read_text().splitlines()[:2]
    assert head.startswith("id,plant_id,area_m2,area_lo_m2,area_hi_m2,")
    lo, area, hi = (float(x) for x in np.array(first.split(","))[[3, 2, 4]])
    assert lo <= area <= hi


def test_without_an_area_stage_the_flow_is_refused_before_it_runs():
    import laiflow
    from laiflow.errors import LaiflowError

    flow = {
        "laiflow": 1,
        "name": "no-area",
        "stages": [{"type": "ground.ransac_plane"}, {"type": "uncertainty.split_half"}],
    }
    with pytest.raises(LaiflowError, match="needs scale, leaves, leaf_area but no earlier stage provides them"):
        laiflow.run(np.random.default_rng(0).random((500, 3)), flow, progress=False)
