"""Up from the cloud's shape (laiflow.geometry.ground.up) and how the ground stage says where up came from."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import laiflow
from laiflow.geometry._core.spacing import point_spacing
from laiflow.geometry.ground.up import estimate_up
from laiflow.testing.shapes import plant

Z = np.array([0.0, 0.0, 1.0])
TURNS = {
    "-y": Rotation.from_rotvec([math.pi / 2, 0.0, 0.0]),  # z -> -y
    "+x": Rotation.from_rotvec([0.0, math.pi / 2, 0.0]),  # z -> +x
    "upside down": Rotation.from_rotvec([math.pi, 0.0, 0.0]),
    "arbitrary": Rotation.from_rotvec([0.9, -1.7, 0.4]),
}


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def soil_patch(seed: int, spacing: float = 0.01) -> np.ndarray:
    """A 1.2 m x 1.2 m rough soil patch around the plant's foot (z = 0)."""
    gen = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(-0.6, 0.6, spacing), np.arange(-0.6, 0.6, spacing))
    return np.c_[x.ravel(), y.ravel(), 0.003 * gen.standard_normal(x.size)]


@pytest.mark.parametrize("turn", list(TURNS))
@pytest.mark.parametrize("seed", [0, 2])
def test_estimate_up_of_a_turned_plant(turn, seed):
    """A plant (stem, seven arched leaves) turned so that up is -y, +x, -z or arbitrary: its up within 5 deg."""
    pts, _ = plant(seed, n_leaves=7, height=0.8)
    rot = TURNS[turn]
    moved = 3.0 * rot.apply(pts) + [1.0, -2.0, 5.0]  # any unit, anywhere
    est = estimate_up(moved, spacing=point_spacing(moved), rng=0)
    assert angle_deg(est.up, rot.apply(Z)) < 5.0, est.reason
    assert est.method == "stem column" and est.confidence == "sure", est.reason
    assert np.linalg.norm(est.up) == pytest.approx(1.0)


def test_estimate_up_without_a_stem_is_unsure():
    """A cloud with no stem column (a flat sheet): some axis, said to be unsure."""
    gen = np.random.default_rng(0)
    sheet = np.c_[gen.uniform(0, 1, (3000, 2)), 0.001 * gen.standard_normal(3000)]
    est = estimate_up(sheet, spacing=point_spacing(sheet), rng=0)
    assert est.confidence == "unsure"


def test_estimate_up_needs_points_and_a_spacing():
    with pytest.raises(ValueError, match="20 points"):
        estimate_up(np.zeros((5, 3)), spacing=0.01)


@pytest.mark.parametrize("turn", ["-y", "arbitrary"])
def test_ground_stage_without_soil_estimates_up_and_says_so(turn):
    """laiflow.run without --up on a turned plant-only cloud: up estimated, recorded, no warning."""
    pts, _ = plant(0, n_leaves=7, height=0.8)
    rot = TURNS[turn]
    res = laiflow.run(rot.apply(pts) + [1.0, 2.0, 3.0], plant_height=0.8, progress=False)
    up = res.data["up"]
    assert up["source"] == "estimated" and up["method"] == "stem column" and up["confidence"] == "sure"
    assert angle_deg(np.asarray(up["vector"]), rot.apply(Z)) < 5.0
    assert angle_deg(np.asarray(res.data["ground_plane"]["normal"]), rot.apply(Z)) < 5.0
    assert res.data["ground_plane"]["found"] is False
    assert "no_ground" not in {w["code"] for w in res.warnings}


@pytest.mark.parametrize("turn", ["-y", "upside down"])
def test_ground_stage_with_soil_takes_its_normal(turn):
    """With soil the soil's normal (towards the plants) is up, said as such."""
    pts, _ = plant(1, n_leaves=6, height=0.6)
    rot = TURNS[turn]
    cloud = rot.apply(np.vstack([pts, soil_patch(1)]))
    res = laiflow.run(cloud, plant_height=0.6, progress=False)
    assert res.data["up"]["source"] == "soil normal"
    assert res.data["ground_plane"]["found"] is True
    assert angle_deg(np.asarray(res.data["up"]["vector"]), rot.apply(Z)) < 3.0


def test_given_up_is_recorded_as_given():
    pts, _ = plant(0, n_leaves=5, height=0.6)
    res = laiflow.run(pts, plant_height=0.6, up="z", progress=False)
    assert res.data["up"]["source"] == "given"
    assert res.data["up"]["vector"] == [0.0, 0.0, 1.0]
