"""Leaf blade geometry, plant biometrics, layouts and the projected-area raster."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from laiflow.cloud import PointClass
from laiflow.errors import UsageError
from laiflow.synth.layout import ROW_SPACING_M, layout_positions, layout_slots
from laiflow.synth.leaf import LeafParams, leaf_surface, leaf_truth, midrib_curve, width_profile
from laiflow.synth.plant import make_plant, plant_reach, stem_mesh
from laiflow.synth.projected import projected_area
from laiflow.synth.surfaces import LEAF_NU, LEAF_NV, SurfaceBuilder, leaf_grid

FLAT = dict(fold_deg=0.0, twist_deg=0.0, wave_amp_m=0.0)


def _profile_integral(lp: LeafParams, n: int = 200_001) -> float:
    u = np.linspace(0.0, 1.0, n)
    return float(np.trapezoid(width_profile(u, u_max=lp.u_max, base_frac=lp.base_width_frac), u))


def test_width_profile_shape():
    u = np.linspace(0, 1, 10_001)
    w = width_profile(u, u_max=0.6, base_frac=0.35)
    assert w[0] == pytest.approx(0.35)
    assert w[-1] == pytest.approx(0.0, abs=1e-12)
    assert u[np.argmax(w)] == pytest.approx(0.6, abs=1e-3)
    assert w.max() == pytest.approx(1.0)
    assert np.all(np.diff(w[u <= 0.6]) >= 0) and np.all(np.diff(w[u >= 0.6]) <= 0)


@settings(max_examples=25, deadline=None)
@given(
    length=st.floats(0.2, 1.0),
    wfrac=st.floats(0.05, 0.10),
    th0=st.floats(20, 50),
    th1=st.floats(60, 160),
    umax=st.floats(0.55, 0.65),
    az=st.floats(0, 360),
)
def test_untwisted_flat_blade_area_is_exact(length, wfrac, th0, th1, umax, az):
    # Without fold, twist or waves the blade is a developable strip: area = L W int(f).
    lp = LeafParams(
        length_m=length,
        max_width_m=wfrac * length,
        theta0_deg=th0,
        theta_tip_deg=th1,
        u_max=umax,
        azimuth_deg=az,
        **FLAT,
    )
    m = leaf_truth(leaf_surface(lp, LEAF_NU, LEAF_NV)[0])
    exact = length * wfrac * length * _profile_integral(lp)
    assert m["area_m2"] == pytest.approx(exact, rel=2e-3)
    assert m["midrib_length_m"] == pytest.approx(length, rel=1e-4)
    assert m["max_width_m"] == pytest.approx(wfrac * length, rel=1e-3)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_truth_area_matches_finer_triangulation(seed):
    rng = np.random.default_rng(seed)
    lp = LeafParams(
        length_m=rng.uniform(0.3, 0.9),
        max_width_m=0.06,
        fold_deg=rng.uniform(0, 30),
        twist_deg=rng.uniform(-35, 35),
        wave_amp_m=rng.uniform(0, 0.006),
        wave_len_m=rng.uniform(0.035, 0.07),
        theta_tip_deg=rng.uniform(90, 150),
    )
    coarse = leaf_truth(leaf_grid(lp))
    fine = leaf_truth(leaf_surface(lp, 4 * LEAF_NU, 4 * LEAF_NV)[0])
    for k in ("area_m2", "midrib_length_m", "max_width_m"):
        assert coarse[k] == pytest.approx(fine[k], rel=5e-3), k
    # Folding and waves add surface but never remove it.
    flat = leaf_truth(leaf_grid(replace(lp, **FLAT)))
    assert coarse["area_m2"] >= flat["area_m2"] * (1 - 1e-3)
    assert coarse["max_width_m"] >= lp.max_width_m * (1 - 1e-3)


def test_midrib_rises_then_droops():
    lp = LeafParams(theta0_deg=30, theta_tip_deg=140, length_m=0.8)
    pts, tan = midrib_curve(lp, np.linspace(0, 1, 401))
    assert np.allclose(np.linalg.norm(tan, axis=1), 1.0)
    top = np.argmax(pts[:, 2])
    assert 0 < top < 400 and pts[-1, 2] < pts[top, 2] - 0.05
    assert np.degrees(np.arccos(tan[0, 2])) == pytest.approx(30.0)


@pytest.mark.parametrize("stage", [5, 6, 8, 10])
def test_plant_biometrics(stage):
    p = make_plant(np.zeros(3), stage=stage, rng=stage)
    assert len(p.leaves) == stage
    lengths = np.array([lp.length_m for lp in p.leaves])
    assert 0.15 < lengths.min() and lengths.max() < 1.2
    assert np.argmax(lengths) not in (0,) and lengths[0] < lengths.max() * 0.8  # bottom leaves shorter
    heights = np.array([lp.origin[2] for lp in p.leaves])
    assert np.all(np.diff(heights) > 0) and heights[-1] <= p.stem_height_m + 1e-9
    az = np.array([lp.azimuth_deg for lp in p.leaves])
    turn = np.abs((np.diff(az) + 180) % 360 - 180)  # alternate sides: ~180 deg +- jitter
    assert np.all(turn >= 180 - 40)
    for lp in p.leaves:
        assert 0.05 <= lp.max_width_m / lp.length_m <= 0.10 and 20 <= lp.theta0_deg <= 50
        assert leaf_grid(lp)[..., 2].min() > 0.0  # never below the soil at the stem foot
    v, t = stem_mesh(p)
    assert v[:, 2].max() > p.stem_height_m and t.max() < len(v)
    assert 0.008 <= p.stem_radius_m <= 0.012


def test_plant_is_seeded():
    a = make_plant(np.zeros(3), stage=7, rng=5)
    b = make_plant(np.zeros(3), stage=7, rng=5)
    c = make_plant(np.zeros(3), stage=7, rng=6)
    assert a.leaves == b.leaves and a.leaves != c.leaves


@pytest.mark.parametrize("layout,n", [("exp1", 1), ("exp2", 2), ("exp3", 3), ("exp4", 4), ("exp5", 5), ("exp6", 6)])
def test_layout_counts_and_rows(layout, n):
    slots = layout_slots(layout)
    assert len(slots) == n
    xy = layout_positions(slots, rng=0)
    rows = np.array([s[0] for s in slots])
    if rows.max() > 0:  # rows 22 in apart (+- across-row jitter)
        gap = xy[rows == 1, 1].mean() - xy[rows == 0, 1].mean()
        assert gap == pytest.approx(ROW_SPACING_M, abs=0.03)
    if n > 1:
        d = cKDTree(xy).query(xy, k=2)[0][:, 1]
        assert d.min() > 0.1


def test_exp5_is_exp6_with_a_gap():
    assert set(layout_slots("exp6")) - set(layout_slots("exp5")) == {(1, 1)}


def test_grid_and_row_layouts():
    assert len(layout_slots("grid", rows=3, plants_per_row=4)) == 12
    assert len(layout_slots("grid", rows=2, n_plants=5)) == 5
    assert layout_slots("row", n_plants=4) == [(0, 0), (0, 1), (0, 2), (0, 3)]
    for bad in (dict(layout="nope"), dict(layout="row"), dict(layout="grid", rows=2, plants_per_row=2, n_plants=9)):
        with pytest.raises(UsageError):
            layout_slots(**bad)


def test_plant_reach_bounds_leaves():
    p = make_plant(np.array([0.3, -0.2, 0.0]), stage=8, rng=1)
    r = plant_reach(p)
    for lp in p.leaves:
        v = leaf_grid(lp)
        assert np.hypot(v[..., 0] - 0.3, v[..., 1] + 0.2).max() <= r + 0.01


def _flat_leaf(z: float, x0: float = 0.0, length: float = 0.5) -> LeafParams:
    return LeafParams(origin=(x0, 0.0, z), theta0_deg=90, theta_tip_deg=90, length_m=length, max_width_m=0.05, **FLAT)


def _surfaces(leaves):
    b = SurfaceBuilder()
    for i, lp in enumerate(leaves):
        b.add_leaf(lp, leaf_id=i, plant_id=0, color=(0, 1, 0), tip_color=(0, 1, 0))
    return b.build()


@pytest.mark.parametrize(
    "leaves,expected",
    [
        ([_flat_leaf(0.2)], "one"),
        ([_flat_leaf(0.2), _flat_leaf(0.4)], "one"),  # stacked: the union is one blade
        ([_flat_leaf(0.2), _flat_leaf(0.3, x0=2.0)], "sum"),  # apart: the union is the sum
    ],
)
def test_projected_area_of_flat_blades(leaves, expected):
    surf = _surfaces(leaves)
    one = leaf_truth(leaf_grid(leaves[0]))["area_m2"]
    want = one if expected == "one" else sum(leaf_truth(leaf_grid(lp))["area_m2"] for lp in leaves)
    assert projected_area(surf, cell_m=0.0005) == pytest.approx(want, rel=4e-3)


def _brute_union_area(surf, n: int, rng) -> tuple[float, float]:
    """Monte-Carlo area of the union of the triangles projected on z = 0 (point-in-triangle tests)."""
    tri2 = surf.vertices[surf.triangles][:, :, :2]
    lo, hi = tri2.reshape(-1, 2).min(0), tri2.reshape(-1, 2).max(0)
    q = rng.uniform(lo, hi, (n, 2))
    cen = tri2.mean(axis=1)
    rad = np.linalg.norm(tri2 - cen[:, None], axis=2).max()
    inside = np.zeros(n, bool)
    with np.errstate(divide="ignore", invalid="ignore"):  # zero-width tip triangles
        _point_in_triangles(q, tri2, cen, rad, inside)
    box = float(np.prod(hi - lo))
    p = inside.mean()
    return box * p, box * np.sqrt(p * (1 - p) / n)


def _point_in_triangles(q, tri2, cen, rad, inside):
    for qi, cand in enumerate(cKDTree(cen).query_ball_point(q, rad)):
        if not cand:
            continue
        t = tri2[cand]
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        den = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        l1 = ((b[:, 1] - c[:, 1]) * (q[qi, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (q[qi, 1] - c[:, 1])) / den
        l2 = ((c[:, 1] - a[:, 1]) * (q[qi, 0] - c[:, 0]) + (a[:, 0] - c[:, 0]) * (q[qi, 1] - c[:, 1])) / den
        inside[qi] = np.any((l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1))


def test_projected_area_matches_brute_force_union():
    p = make_plant(np.zeros(3), stage=5, rng=3)
    surf = _surfaces(p.leaves)
    brute, se = _brute_union_area(surf, 40_000, np.random.default_rng(0))
    got = projected_area(surf)
    total = surf.areas().sum()
    assert got < total
    assert abs(got - brute) < 4 * se + 1e-5
    assert surf.cls.max() == PointClass.LEAF
