"""The leaf fit hands the outline what it already computed: the points' feet on the smooth blade.

Exact speed-ups (issue 27's per-leaf time): the answers are those of the code that recomputed them,
to float rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.leaf.fit import fit_leaf
from laiflow.geometry.leaf.outline import LeafFit, leaf_outline
from laiflow.synth import primitives as P
from laiflow.synth.leaf import LeafParams


def _blade(seed: int, n: int) -> np.ndarray:
    return P.maize_blade(
        LeafParams(length_m=0.6, max_width_m=0.08), n_points=n, noise_normal_m=0.002, outlier_fraction=0.01, rng=seed
    ).points


@pytest.mark.parametrize(("seed", "n"), [(0, 2000), (1, 9000)])
def test_the_fit_keeps_each_points_foot_on_the_smooth_blade(seed, n):
    pts = _blade(seed, n)
    fr, lc = fit_leaf(pts, rng=seed)
    have = np.isfinite(lc.s)
    assert lc.surface is not None and lc.surface.shape == pts.shape
    assert np.isnan(lc.surface[~have]).all()
    # the foot the fit found is where to_world puts the point's (s, t) (its Newton solve, to 1e-13)
    np.testing.assert_allclose(lc.surface[have], fr.to_world(lc.s[have], lc.t[have]), rtol=0, atol=1e-11)


@pytest.mark.parametrize(("seed", "n"), [(0, 2000), (1, 9000)])
def test_the_outline_on_the_kept_feet_is_the_outline_solved_anew(seed, n):
    fit = LeafFit(*fit_leaf(_blade(seed, n), rng=seed))
    lc, use = fit.coords, fit.coords.inlier
    kept = fit.outline()
    anew = leaf_outline(lc.s[use], lc.t[use], spacing=fit.frame.spacing_m, frame=fit.frame)
    np.testing.assert_array_equal(kept.triangles, anew.triangles)
    for name in ("area_m2", "area_2d_m2", "triangle_area_m2", "filled_m2"):
        assert getattr(kept, name) == pytest.approx(getattr(anew, name), rel=1e-11, abs=0)
