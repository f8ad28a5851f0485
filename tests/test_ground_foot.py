"""The base of a cloud without soil is the stem foot, never the lowest point; a pot is ground (issue 28, item 4)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import laiflow
from laiflow.cloud import PointClass
from laiflow.geometry.ground.foot import BASE_PERCENTILE, fallback_base
from laiflow.synth import make_scene

Z = np.array([0.0, 0.0, 1.0])


def _stem_and_leaves(rng, *, spacing=0.004):
    """A 1.2 cm stem 0.8 m tall on z = 0 and four blades leaving it, sampled at about `spacing` (m)."""
    a, z = np.meshgrid(np.arange(0, 2 * np.pi, spacing / 0.012), np.arange(0, 0.8, spacing))
    stem = np.c_[0.012 * np.cos(a.ravel()), 0.012 * np.sin(a.ravel()), z.ravel()]
    leaves = []
    for k, h0 in enumerate((0.2, 0.35, 0.5, 0.65)):
        s, w = np.meshgrid(np.arange(0, 0.5, spacing), np.arange(-0.03, 0.03, spacing))
        az = np.pi * k
        x, y = s.ravel() * np.cos(az) - w.ravel() * np.sin(az), s.ravel() * np.sin(az) + w.ravel() * np.cos(az)
        leaves.append(np.c_[x, y, h0 + 0.6 * s.ravel() - 0.9 * s.ravel() ** 2])
    pts = np.vstack([stem, *leaves])
    return pts + rng.normal(0, spacing / 4, pts.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_strays_below_the_foot_do_not_move_the_base(seed):
    rng = np.random.default_rng(seed)
    plant = _stem_and_leaves(rng)
    strays = np.c_[rng.normal(0, 0.04, (40, 2)), -rng.uniform(0.05, 0.20, 40)]  # 5-20 cm below the foot
    pts = np.vstack([plant, strays])
    assert np.percentile(pts @ Z, BASE_PERCENTILE) < -0.05  # the lowest points are the strays
    base = fallback_base(pts, up=Z, spacing=0.004)
    assert base.how.startswith("stem foot")
    assert abs(base.offset) < 0.004  # through the foot at z = 0, within a spacing
    assert fallback_base(plant, up=Z, spacing=0.004).offset == pytest.approx(base.offset, abs=1e-3)


def test_a_cloud_without_a_stem_falls_back_to_the_lowest_points():
    rng = np.random.default_rng(3)
    sheet = np.c_[rng.uniform(0, 0.5, (3000, 2)), 0.3 + 0.01 * rng.standard_normal(3000)]
    base = fallback_base(sheet, up=Z, spacing=0.01)
    assert base.foot is None and base.how.startswith("lowest points")
    assert -base.offset == pytest.approx(np.percentile(sheet[:, 2], BASE_PERCENTILE))


def _to_cloud(scene, metric_points):
    m = np.asarray(scene.truth["transform"])
    return metric_points @ m[:3, :3].T + m[:3, 3]


@pytest.mark.parametrize("seed", [0, 1])
def test_plant_only_cloud_with_strays_below_the_foot_scales_within_2_percent(seed, caplog):
    """Eq. 8 from the plant height: the base at the stem foot, the strays 5-20 cm below ignored."""
    s = make_scene(layout="row", n_plants=1, setting="plant_only", seed=seed, density=0.2)
    t = s.truth
    rng = np.random.default_rng(seed)
    foot = np.asarray(t["plants"][0]["base_m"])
    strays = foot + np.c_[rng.normal(0, 0.03, (15, 2)), -rng.uniform(0.05, 0.20, 15)]
    pts = np.vstack([s.cloud.input_points, _to_cloud(s, strays)])
    up = np.asarray(t["up"])
    assert (
        np.percentile(pts @ up, BASE_PERCENTILE) < (_to_cloud(s, foot[None]) @ up)[0] - 0.03 * t["scale_units_per_m"]
    )  # the old rule's base: among the strays
    with caplog.at_level(logging.INFO, logger="laiflow"):
        res = laiflow.run(pts, plant_height=t["tallest_plant_height_m"], up=tuple(up), progress=False)
    scale_true = 1.0 / t["scale_units_per_m"]
    assert res["scale_m_per_unit"] == pytest.approx(scale_true, rel=0.02)
    assert "no_ground" not in {w["code"] for w in res.warnings}  # --up given: nothing to warn about
    said = [r.getMessage() for r in caplog.records if "base: " in r.getMessage()]
    assert len(said) == 1 and "base: stem foot at" in said[0], said


def test_without_up_the_no_ground_warning_names_the_option():
    s = make_scene(layout="row", n_plants=1, setting="plant_only", seed=0, density=0.2, transform=False)
    res = laiflow.run(s.cloud.input_points, plant_height=s.truth["tallest_plant_height_m"], progress=False)
    (w,) = [w for w in res.warnings if w["code"] == "no_ground"]
    assert "--up" in w["message"] and "up_hint" not in w["message"]


@pytest.mark.parametrize("seed", [2, 3])
def test_potted_plant_pot_is_ground_and_scale_within_2_percent(seed):
    """The pot (its wall, rim and foot) and what it stands on are ground; Eq. 8 from the pot's soil."""
    s = make_scene(layout="row", n_plants=1, setting="pot", seed=seed)
    t = s.truth
    res = laiflow.run(s.cloud.input_points, plant_height=t["tallest_plant_height_m"], up=tuple(t["up"]), progress=False)
    assert res["scale_m_per_unit"] == pytest.approx(1.0 / t["scale_units_per_m"], rel=0.02)
    pot = s.labels["cls"] == PointClass.GROUND
    assert (np.asarray(res.cloud.cls)[pot] == PointClass.GROUND).mean() > 0.99
