"""The blur deconvolution of the leaf-surface area (laiflow.geometry.leaf.blur, area.som's deblur) on known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.area.som import leaf_surface_area
from laiflow.geometry.leaf.blur import deconvolved_width, normal_noise, normal_noise_in, quantile_width_ratio
from laiflow.geometry.leaf.outline import fit_once
from laiflow.geometry.leaf.working_set import SLAB_NEIGHBOURS, spacing_slab_table


@pytest.mark.parametrize("r", [0.0, 0.05, 0.2, 0.5, 1.0, 3.0])
def test_deconvolved_width_inverts_the_blurred_quantile_width(r: float) -> None:
    width = 0.03
    measured = width * float(quantile_width_ratio(r))
    assert float(deconvolved_width(measured, r * width)) == pytest.approx(width, rel=1e-4)


def test_quantile_width_of_a_blurred_strip_matches_a_sample() -> None:
    # the closed form against 200 000 draws of U(-1/2, 1/2) + N(0, 0.3^2), by band_edges' rule
    gen = np.random.default_rng(0)
    x = gen.random(200_000) - 0.5 + gen.normal(0.0, 0.3, 200_000)
    q10, q30, q70, q90 = np.quantile(x, [0.1, 0.3, 0.7, 0.9])
    sample = (q90 + 0.5 * (q90 - q70)) - (q10 - 0.5 * (q30 - q10))
    assert float(quantile_width_ratio(0.3)) == pytest.approx(sample, rel=0.01)


def test_normal_noise_sees_blur_not_waves() -> None:
    gen = np.random.default_rng(1)
    s, t = gen.random((2, 3000)) * [[0.5], [0.08]]
    waves = 0.01 * (t / 0.04) ** 2 * np.sin(2 * np.pi * s / 0.05)  # 10 mm margin ruffles, no noise
    assert normal_noise(s, t, waves) < 0.001
    assert normal_noise(s, t, waves + gen.normal(0.0, 0.004, 3000)) == pytest.approx(0.004, rel=0.15)


def _strip(gen: np.random.Generator, n: int, width: float, length: float = 0.4) -> np.ndarray:
    return gen.random((n, 2)) * [length, width] - [0.0, width / 2]


@pytest.mark.parametrize("seed", range(6))
def test_thick_blurred_strip_does_not_come_out_large(seed: int) -> None:
    # 0.4 x 0.03 m strip (120 cm2), 1000 points blurred by 4 mm in every direction (a slab ~8 mm
    # thick): the outline alone had come out up to 8.5 % large on these seeds
    gen = np.random.default_rng(seed)
    u = _strip(gen, 1000, 0.03)
    pts = np.c_[u, np.zeros(len(u))] + gen.normal(0.0, 0.004, (len(u), 3))
    res = leaf_surface_area(pts, rng=0)
    assert res.area_m2 / 0.012 - 1.0 == pytest.approx(0.0, abs=0.05)
    assert res.diagnostics["normal_noise_m"] == pytest.approx(0.004, rel=0.2)


def test_ruffled_strip_keeps_its_area() -> None:
    # 0.5 x 0.08 m strip whose margins wave by 10 mm (wavelength 5 cm), its points tight on it
    # (0.5 mm noise): the blur found is the noise's, and the deconvolution takes no area off
    gen = np.random.default_rng(2)
    u = _strip(gen, 4000, 0.08, length=0.5)
    z = 0.01 * (u[:, 1] / 0.04) ** 2 * np.sin(2 * np.pi * u[:, 0] / 0.05)
    pts = np.c_[u, z] + gen.normal(0.0, 0.0005, (len(u), 3))
    res = leaf_surface_area(pts, rng=0)
    plain = leaf_surface_area(pts, rng=0, deblur=False)
    assert res.diagnostics["normal_noise_m"] < 0.001
    # its true area is 435.5 cm2, which the smooth mid-surface lattice misses by about 10 % with or
    # without the deconvolution (docs/method.md, Leaf surface, failure modes): no less than without
    assert res.area_m2 >= 0.995 * plain.area_m2


@pytest.mark.parametrize("share", [1.0, 0.8, 0.3])
def test_normal_noise_off_the_slab_table_is_the_trees(share: float) -> None:
    # members scattered among the table's points; with a third only, many rows hold fewer than 8
    # members and are queried exactly
    gen = np.random.default_rng(int(10 * share))
    s, t = gen.random((2, 3000)) * [[0.5], [0.08]]
    h = gen.normal(0.0, 0.002, 3000) + 0.004 * np.sin(2 * np.pi * s / 0.05)
    member = gen.random(3000) < share
    _, _, table = spacing_slab_table(s, t, h, np.ones(3000, bool), sigma_h=0.002)
    assert table is not None and table.shape == (3000, SLAB_NEIGHBOURS + 1)
    want = normal_noise(s[member], t[member], h[member])
    assert normal_noise_in(s, t, h, member, table) == pytest.approx(want, rel=1e-12)
    assert normal_noise_in(s, t, h, np.arange(3000) < 8, table) == 0.0


def test_the_fit_keeps_the_inliers_normal_noise() -> None:
    gen = np.random.default_rng(3)
    u = gen.random((4000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    leaf = np.c_[u, 0.1 * u[:, 0] ** 2 + gen.normal(0.0, 0.001, 4000)]
    lc = fit_once(leaf, rng=0).coords
    use = lc.inlier
    assert lc.normal_noise_m == pytest.approx(normal_noise(lc.s[use], lc.t[use], lc.h[use]), rel=1e-12)
