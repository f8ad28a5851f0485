"""Cupped and rolled blades of known area (laiflow.geometry.leaf.section, area.leaf_surface's ``sections``)."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.area.som import leaf_surface_area
from laiflow.geometry.leaf.outline import fit_once
from laiflow.geometry.leaf.section import HALF_TURN_DEG, section_arcs

LENGTH, WIDTH = 0.2, 0.03


def _arc_blade(turn_deg: float, noise: float, seed: int = 1, n: int = 6000) -> np.ndarray:
    """A straight blade LENGTH x WIDTH whose section is a circular arc turning by ``turn_deg`` from margin
    to margin (0: flat; 360: a closed tube of circumference WIDTH), evenly sampled, isotropic noise."""
    gen = np.random.default_rng(seed)
    u, v = gen.random(n) * LENGTH, gen.random(n) - 0.5
    if turn_deg == 0:
        pts = np.c_[v * WIDTH, np.zeros(n), u]
    else:
        r, ang = WIDTH / np.radians(turn_deg), v * np.radians(turn_deg)
        pts = np.c_[r * np.sin(ang), r * (1 - np.cos(ang)), u]
    return pts + gen.normal(0.0, noise, (n, 3))


@pytest.mark.parametrize("noise", [0.0005, 0.001])
def test_a_blade_rolled_into_a_closed_tube_keeps_its_area(noise: float) -> None:
    # 60 cm2 rolled into a tube 4.8 mm in radius: the profile n = g(b) folds the far side of the tube
    # onto the near one and the old estimator read half the area (-48 %); with 2 mm of noise the tube
    # is within SECTION_RADIUS_NOISE sigmas and is left as it was (-58 %)
    pts = _arc_blade(360.0, noise)
    fit = fit_once(pts, rng=0)
    assert leaf_surface_area(pts, fit=fit).area_m2 == pytest.approx(LENGTH * WIDTH, rel=0.08)
    assert leaf_surface_area(pts, fit=fit, sections=False).area_m2 < 0.6 * LENGTH * WIDTH


def test_a_deep_cup_keeps_its_area() -> None:
    # a 300 deg cup with 2 mm noise: -9.6 % before, its section measured by its arc since
    pts = _arc_blade(300.0, 0.002)
    fit = fit_once(pts, rng=0)
    assert leaf_surface_area(pts, fit=fit).area_m2 == pytest.approx(LENGTH * WIDTH, rel=0.05)
    assert leaf_surface_area(pts, fit=fit, sections=False).area_m2 < 0.92 * LENGTH * WIDTH


@pytest.mark.parametrize("turn", [0.0, 90.0])
def test_flat_and_gently_cupped_blades_are_left_alone(turn: float) -> None:
    pts = _arc_blade(turn, 0.001)
    fit = fit_once(pts, rng=0)
    lc = fit.coords
    sec = section_arcs(pts[lc.inlier], lc.s[lc.inlier], lc.t[lc.inlier], fit.frame)
    assert np.all(np.degrees(sec.extent) < HALF_TURN_DEG)
    assert np.all(sec.factor == 1.0)
    assert leaf_surface_area(pts, fit=fit).area_m2 == leaf_surface_area(pts, fit=fit, sections=False).area_m2


def test_the_section_arc_of_a_closed_tube_is_its_circumference() -> None:
    pts = _arc_blade(360.0, 0.0005)
    fit = fit_once(pts, rng=0)
    lc = fit.coords
    sec = section_arcs(pts[lc.inlier], lc.s[lc.inlier], lc.t[lc.inlier], fit.frame)
    assert np.median(sec.extent) == pytest.approx(2 * np.pi, rel=0.1)  # 338 deg: the seam of a closed ring
    assert np.median(sec.arc) == pytest.approx(WIDTH, rel=0.08)
