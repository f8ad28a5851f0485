"""The ruffle area of the leaf-surface area (laiflow.geometry.leaf.ruffle, area.som's ruffles) on known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.area.som import leaf_surface_area
from laiflow.geometry.leaf.ruffle import (
    RUFFLE_MAX_NEIGHBOURS,
    RUFFLE_NEIGHBOURS,
    cell_factors,
    neighbours_for,
    ruffle_factors,
    surface_slopes,
)

LENGTH, WIDTH = 0.5, 0.08


def _strip(gen: np.random.Generator, n: int) -> np.ndarray:
    return gen.random((n, 2)) * [LENGTH, WIDTH] - [0.0, WIDTH / 2]


def _waves(u: np.ndarray, amp: float, wavelength: float) -> tuple[np.ndarray, np.ndarray]:
    """Margin waves ``amp (t / half width)**2 sin(2 pi s / wavelength)`` at ``u`` and their true surface factor."""
    s, t = u[:, 0], u[:, 1]
    half = WIDTH / 2
    k = 2 * np.pi / wavelength
    z = amp * (t / half) ** 2 * np.sin(k * s)
    zs = amp * (t / half) ** 2 * k * np.cos(k * s)
    zt = amp * 2 * t / half**2 * np.sin(k * s)
    return z, np.sqrt(1 + zs**2 + zt**2)


def _true_area(amp: float, wavelength: float) -> float:
    s = np.linspace(0.0, LENGTH, 4001)
    t = np.linspace(-WIDTH / 2, WIDTH / 2, 801)
    grid = np.stack(np.meshgrid(s, t, indexing="ij"), -1).reshape(-1, 2)
    f = _waves(grid, amp, wavelength)[1].reshape(len(s), len(t))
    return float(np.trapezoid(np.trapezoid(f, t, axis=1), s))


def test_true_area_of_the_waves() -> None:
    # the reference itself: flat 400 cm2; 10 mm waves of 5 cm wavelength add 8.9 %
    assert _true_area(0.0, 0.05) == pytest.approx(0.04, rel=1e-9)
    assert _true_area(0.01, 0.05) / 0.04 == pytest.approx(1.0888, abs=2e-4)


def test_slopes_of_a_tilted_plane_are_exact_and_noiseless() -> None:
    gen = np.random.default_rng(0)
    u = _strip(gen, 2000)
    g, c, _ = surface_slopes(u[:, 0], u[:, 1], 0.3 * u[:, 0] - 0.2 * u[:, 1])
    assert np.allclose(g, [0.3, -0.2], atol=1e-9)
    assert np.abs(c).max() < 1e-20
    f = ruffle_factors(u[:, 0], u[:, 1], 0.3 * u[:, 0] - 0.2 * u[:, 1])
    assert np.allclose(f, np.sqrt(1 + 0.3**2 + 0.2**2))


@pytest.mark.parametrize(("n", "noise"), [(4000, 0.001), (4000, 0.003), (1000, 0.003), (3000, 0.005)])
def test_noise_is_not_ruffle(n: int, noise: float) -> None:
    # pure noise on a flat blade: the raw slopes' factor is well above 1, the corrected one is 1
    gen = np.random.default_rng(n + int(noise * 1e4))
    u = _strip(gen, n)
    h = gen.normal(0.0, noise, n)
    g, _, _ = surface_slopes(u[:, 0], u[:, 1], h)
    raw = float(np.mean(np.sqrt(1 + (g * g).sum(1))))
    f = float(np.mean(ruffle_factors(u[:, 0], u[:, 1], h)))
    assert f == pytest.approx(1.0, abs=0.004)
    if noise >= 0.003:
        assert raw > 1.01  # the correction is doing the work
    assert RUFFLE_NEIGHBOURS <= neighbours_for(u[:, 0], u[:, 1], h) <= RUFFLE_MAX_NEIGHBOURS


@pytest.mark.parametrize("seed", range(4))
def test_flat_noisy_blade_keeps_its_area(seed: int) -> None:
    # 0.5 x 0.08 m flat blade, 3000 points, 2.5 mm noise in every direction: the ruffle factor
    # adds nothing (noise is not ruffle), so the area is the one without it to 0.5 %
    gen = np.random.default_rng(seed)
    u = _strip(gen, 3000)
    pts = np.c_[u, np.zeros(len(u))] + gen.normal(0.0, 0.0025, (len(u), 3))
    on = leaf_surface_area(pts, rng=0, ruffles=True)
    off = leaf_surface_area(pts, rng=0, ruffles=False)
    assert on.diagnostics["ruffle_factor"] == pytest.approx(1.0, abs=0.005)
    assert on.area_m2 / off.area_m2 == pytest.approx(1.0, abs=0.005)
    assert on.diagnostics["area_sheet_m2"] == pytest.approx(off.area_m2, rel=1e-12)


@pytest.mark.parametrize(("amp", "wavelength"), [(0.01, 0.05), (0.005, 0.05), (0.01, 0.1)])
def test_factors_recover_most_of_the_wave_area(amp: float, wavelength: float) -> None:
    # on the true coordinates (3200 points, the working-set size, 0.5 mm noise): the plane fits
    # over ~2 spacings smooth a 5 cm wave a little, so 75-100 % of the extra area comes back
    gen = np.random.default_rng(3)
    u = _strip(gen, 3200)
    z, _ = _waves(u, amp, wavelength)
    extra = _true_area(amp, wavelength) / (LENGTH * WIDTH) - 1.0
    f = float(np.mean(ruffle_factors(u[:, 0], u[:, 1], z + gen.normal(0.0, 0.0005, len(z))))) - 1.0
    assert 0.75 * extra <= f <= 1.02 * extra


@pytest.mark.parametrize("seed", range(3))
def test_ruffled_blade_gains_the_wave_area(seed: int) -> None:
    # 0.5 x 0.08 m blade with 10 mm margin waves of 5 cm wavelength (435.5 cm2), 4000 points,
    # 1 mm noise: the smooth sheet misses 7-11 %; the ruffle factors give back 5-7 points of it
    gen = np.random.default_rng(seed)
    u = _strip(gen, 4000)
    z, _ = _waves(u, 0.01, 0.05)
    pts = np.c_[u, z] + gen.normal(0.0, 0.001, (len(u), 3))
    true = _true_area(0.01, 0.05)
    on = leaf_surface_area(pts, rng=0, ruffles=True)
    off = leaf_surface_area(pts, rng=0, ruffles=False)
    assert 1.05 <= on.diagnostics["ruffle_factor"] <= 1.09
    assert on.area_m2 / off.area_m2 == pytest.approx(on.diagnostics["ruffle_factor"], rel=1e-9)
    assert abs(on.area_m2 / true - 1) < abs(off.area_m2 / true - 1) - 0.04
    assert on.area_m2 / true - 1 == pytest.approx(0.0, abs=0.06)


@pytest.mark.parametrize("n", [100, 150, 200, 300])
@pytest.mark.parametrize("amp", [0.0, 0.01])
def test_sparse_leaves_do_not_blow_up(n: int, amp: float) -> None:
    # 100-300 points with 2 mm noise: the plane fits grow to hold the noise down, the factor stays
    # within [0.98, 1.1] (never a noise-driven gain) and the area near the one without it
    for seed in range(3):
        gen = np.random.default_rng(100 * n + seed)
        u = _strip(gen, n)
        z, _ = _waves(u, amp, 0.05)
        pts = np.c_[u, z] + gen.normal(0.0, 0.002, (n, 3))
        on = leaf_surface_area(pts, rng=0, ruffles=True)
        off = leaf_surface_area(pts, rng=0, ruffles=False)
        f = on.diagnostics["ruffle_factor"]
        assert np.isfinite(on.area_m2) and 0.98 <= f <= (1.01 if amp == 0.0 else 1.1)
        assert on.area_m2 / off.area_m2 == pytest.approx(f, rel=1e-9)


def test_tiny_inputs() -> None:
    # fewer than 4 points: slopes 0, factor 1; a lattice with no point takes factor 1
    g, c, _ = surface_slopes(np.zeros(3), np.arange(3.0), np.ones(3))
    assert not g.any() and not c.any()
    assert np.allclose(ruffle_factors(np.zeros(3), np.arange(3.0), np.ones(3)), 1.0)
    ns, nt = np.meshgrid(np.linspace(0, 1, 4), np.linspace(0, 1, 3), indexing="ij")
    assert np.array_equal(cell_factors(ns, nt, np.zeros(0), np.zeros(0), np.zeros(0)), np.ones((3, 2)))
    f = cell_factors(ns, nt, np.array([0.1, 0.9]), np.array([0.1, 0.9]), np.array([1.2, 1.0]))
    assert f[0, 0] == 1.2 and f[-1, -1] == 1.0 and f[1, 0] == pytest.approx(1.1)


def test_stage_switches_reach_the_estimator() -> None:
    # area.leaf_surface exposes both corrections; the ruffle area is off by default (tune got worse)
    from laiflow.stages.area import LeafSurface

    p = LeafSurface.Params()
    assert p.ruffles is False and p.deblur is True
    gen = np.random.default_rng(5)
    u = _strip(gen, 3000)
    z, _ = _waves(u, 0.01, 0.05)
    pts = np.c_[u, z] + gen.normal(0.0, 0.001, (len(u), 3))
    assert leaf_surface_area(pts, rng=0).area_m2 == leaf_surface_area(pts, rng=0, ruffles=False).area_m2
