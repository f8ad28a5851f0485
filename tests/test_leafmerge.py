"""Merging leaf fragments: tolerances in node spacings or in leaf half-widths, whichever is larger."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laiflow.geometry.segment.fragments import fragment_ends, merge_fragments


def _strip_pair(*, half_width, spacing, gap, lateral=0.0, turn_deg=0.0, length=0.2, seed=0):
    """Two flat strips along +x (base piece, then tip piece beyond ``gap``), points every ``spacing``.

    Returns points, labels (0 base, 1 tip), midribs (tip first), geodesic distance from the base.
    """
    rng = np.random.default_rng(seed)
    th = np.deg2rad(turn_deg)
    d1 = np.array([np.cos(th), np.sin(th), 0.0])
    across0, across1 = np.array([0.0, 1.0, 0.0]), np.array([-np.sin(th), np.cos(th), 0.0])
    s = np.arange(0.0, length, spacing)
    u = np.arange(-half_width, half_width + 1e-12, spacing)
    ss, uu = (g.ravel() for g in np.meshgrid(s, u))
    a = ss[:, None] * [1.0, 0.0, 0.0] + uu[:, None] * across0
    start1 = np.array([length + gap, lateral, 0.0])
    b = start1 + ss[:, None] * d1 + uu[:, None] * across1
    pts = np.concatenate([a, b]) + rng.normal(0.0, 0.1 * spacing, (len(a) + len(b), 3))
    geo = np.r_[ss, length + gap + ss]
    lab = np.r_[np.zeros(len(a)), np.ones(len(b))].astype(np.int64)
    mid_a = s[::-1, None] * [1.0, 0.0, 0.0]
    mid_b = start1 + s[::-1, None] * d1
    return pts, lab, [mid_a, mid_b], geo


HW = 0.03  # half-width of the strips, m


@pytest.mark.parametrize(
    "gap_hw, lateral_hw, turn_deg, merged",
    [
        (1.0, 0.0, 0.0, True),
        (4.0, 0.0, 10.0, True),  # a crossing leaf two widths wide: 12 node spacings at ns = hw / 3
        (5.5, 1.0, 0.0, True),
        (2.0, 2.0, 15.0, True),  # the pieces either side of a hole: midribs two half-widths apart
        (-1.5, 2.0, 0.0, True),  # ... overlapping by 1.5 half-widths
        (-3.0, 2.0, 0.0, False),  # ... by 3: side by side, a parallel neighbour
        (-4.0, 0.0, 0.0, True),  # two trajectories along one leaf: midribs overlapping on each other
        (-4.0, 0.5, 5.0, True),
        (-4.0, 1.3, 0.0, True),  # ... run 1.3 half-widths apart (a wide leaf's skeleton): still one leaf
        (-4.0, 1.8, 0.0, False),  # overlapping 1.8 half-widths apart: a neighbour, not the same leaf
        (8.0, 0.0, 0.0, False),  # too far: more than 6 half-widths
        (2.0, 3.5, 0.0, False),  # beside, not ahead: a parallel neighbour
        (2.0, 0.0, 50.0, False),  # turns away
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_tolerances_follow_the_leaf_width_on_dense_clouds(gap_hw, lateral_hw, turn_deg, merged, seed):
    ns = HW / 3  # dense cloud: the node spacing is a third of the half-width
    pts, lab, mids, geo = _strip_pair(
        half_width=HW, spacing=ns / 4, gap=gap_hw * HW, lateral=lateral_hw * HW, turn_deg=turn_deg, seed=seed
    )
    out, new_mid, remap = merge_fragments(pts, lab, mids, geo, node_spacing=ns, half_widths=[HW, HW])
    assert (len(new_mid) == 1) == merged
    assert (remap[lab] == out).all()
    # the same with the half-widths measured on the points
    _out2, new_mid2, _ = merge_fragments(pts, lab, mids, geo, node_spacing=ns)
    assert (len(new_mid2) == 1) == merged


@pytest.mark.parametrize("cross_hw, merged", [(None, False), (0.8, False), (1.6, True)])
@pytest.mark.parametrize("measured", [False, True])
def test_a_gap_may_be_as_wide_as_the_leaf_crossing_it(cross_hw, merged, measured):
    # pieces 8 half-widths apart: too far for the cut leaf's own width, not for a crossing
    # leaf 1.6 times as wide lying across the gap (seen at an angle, it cuts that much out)
    ns = HW / 3
    gap = 8.0 * HW
    pts, lab, mids, geo = _strip_pair(half_width=HW, spacing=ns / 4, gap=gap, seed=5)
    widths = [HW, HW]
    if cross_hw is not None:
        w = cross_hw * HW
        y = np.arange(-0.12, 0.12, ns / 4)
        x = np.arange(-w, w + 1e-12, ns / 4)
        yy, xx = (g.ravel() for g in np.meshgrid(y, x))
        cross = np.column_stack([0.2 + 0.5 * gap + xx, yy, np.full(len(xx), 0.3 * HW)])
        pts = np.concatenate([pts, cross])
        lab = np.r_[lab, np.full(len(cross), 2)]
        geo = np.r_[geo, 0.12 + yy]
        mids = mids + [
            np.column_stack([np.full(20, 0.2 + 0.5 * gap), np.linspace(0.12, -0.12, 20), np.full(20, 0.3 * HW)])
        ]
        widths.append(w)
    _out, new_mid, remap = merge_fragments(
        pts, lab, mids, geo, node_spacing=ns, half_widths=None if measured else widths
    )
    assert (remap[0] == remap[1]) == merged
    assert len(new_mid) == len(mids) - merged
    if cross_hw is not None:
        assert remap[2] not in (remap[0], remap[1])  # the crossing leaf stays itself


@pytest.mark.parametrize(
    "gap_hw, lateral_hw, filled, merged",
    [
        (7.5, 0.0, True, True),  # past 6 half-widths, but the leaf runs on between the pieces
        (7.5, 0.0, False, False),  # ... the same gap with nothing in it
        (4.0, 3.0, True, True),  # 3 half-widths off the heading (a curving leaf), the chord on points
        (4.0, 3.0, False, False),
        (10.0, 0.0, True, False),  # too far even so
        (4.0, 4.0, True, False),  # too far aside even so
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_a_gap_the_leaf_runs_on_through_allows_more(gap_hw, lateral_hw, filled, merged, seed):
    # The share-out gives the points of a leaf where another crosses it to the crossing
    # leaf: the two pieces' ends then lie farther apart (or, on a curving leaf, farther
    # off the heading) than a hole would leave them, but the straight chord between
    # them stays on the cloud. Across air it does not.
    ns = HW / 3
    gap, lat = gap_hw * HW, lateral_hw * HW
    pts, lab, mids, geo = _strip_pair(half_width=HW, spacing=ns / 4, gap=gap, lateral=lat, seed=seed)
    a, b = np.array([0.2, 0.0, 0.0]), np.array([0.2 + gap, lat, 0.0])
    # a narrow crossing leaf over the middle of the gap, along y, labelled 2
    y = np.arange(-0.15, 0.15, ns / 4)
    x = np.arange(-0.5 * HW, 0.5 * HW + 1e-12, ns / 4)
    yy, xx = (g.ravel() for g in np.meshgrid(y, x))
    mid_gap = 0.5 * (a + b)
    parts = [np.column_stack([mid_gap[0] + xx, yy, np.full(len(xx), 0.1 * HW)])]
    if filled:  # the cut leaf's own points in the gap, given to the crossing leaf
        t = np.arange(ns / 4, 1.0, ns / 4 / np.linalg.norm(b - a))
        u = np.arange(-HW, HW + 1e-12, ns / 4)
        tt, uu = (g.ravel() for g in np.meshgrid(t, u))
        d = (b - a) / np.linalg.norm(b - a)
        side = np.array([-d[1], d[0], 0.0])
        parts.append(a + tt[:, None] * (b - a) + uu[:, None] * side)
    fill = np.concatenate(parts)
    pts = np.concatenate([pts, fill])
    lab = np.r_[lab, np.full(len(fill), 2)]
    geo = np.r_[geo, np.full(len(fill), 0.2 + 0.5 * gap)]
    mids = mids + [np.column_stack([np.full(20, mid_gap[0]), np.linspace(0.15, -0.15, 20), np.full(20, 0.1 * HW)])]
    _out, _new_mid, remap = merge_fragments(pts, lab, mids, geo, node_spacing=ns, half_widths=[HW, HW, 0.5 * HW])
    assert (remap[0] == remap[1]) == merged
    assert remap[2] not in (remap[0], remap[1])


def test_without_widths_the_node_spacing_floors_apply():
    # zero half-width (lines): only max_gap and max_offset, in node spacings, count
    ns = 0.02
    for gap_ns, merged in ((3.5, True), (5.0, False)):
        pts, lab, mids, geo = _strip_pair(half_width=0.0, spacing=0.005, gap=gap_ns * ns)
        _, new_mid, _ = merge_fragments(pts, lab, mids, geo, node_spacing=ns, half_widths=[0.0, 0.0])
        assert (len(new_mid) == 1) == merged


@pytest.mark.parametrize("hw", [0.01, 0.02, 0.04])
def test_measured_half_width_of_a_strip(hw):
    pts, lab, mids, geo = _strip_pair(half_width=hw, spacing=hw / 10, gap=hw, seed=3)
    _, ends = fragment_ends(pts, lab, mids, geo, node_spacing=hw)
    for e in ends:
        assert e is not None
        assert abs(e[0].half_width - hw) < 0.1 * hw and e[0].half_width == e[1].half_width


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(0.01, 100.0), seed=st.integers(0, 2**16), gap_hw=st.floats(0.5, 9.0))
def test_merging_is_scale_free(scale, seed, gap_hw):
    ns = HW / 3
    pts, lab, mids, geo = _strip_pair(half_width=HW, spacing=ns / 4, gap=gap_hw * HW, seed=seed)
    ref = merge_fragments(pts, lab, mids, geo, node_spacing=ns)
    got = merge_fragments(pts * scale, lab, [m * scale for m in mids], geo * scale, node_spacing=ns * scale)
    assert np.array_equal(ref[0], got[0]) and len(ref[1]) == len(got[1])
    assert (len(ref[1]) == 1) == (gap_hw <= 6.0 - 0.3) or 5.7 < gap_hw < 6.3  # 6 half-widths, float margin


@pytest.mark.parametrize("seed", range(10))
def test_pair_prefilter_keeps_every_pair_the_full_loop_would_merge(seed, monkeypatch):
    """merge_fragments tests only the pairs pairs_within_reach keeps: same labels and midribs as over all pairs."""
    import laiflow.geometry.segment.fragments as fr

    rng = np.random.default_rng(seed)
    parts = []
    for k in range(6):  # six strips, each cut into two pieces at a gap, turn and offset about the limits
        gap_hw, lateral_hw, turn = rng.uniform(0.0, 12.0), rng.uniform(0.0, 4.0), rng.uniform(0.0, 60.0)
        pts, lab, mids, geo = _strip_pair(
            half_width=HW, spacing=0.01, gap=gap_hw * HW, lateral=lateral_hw * HW, turn_deg=turn, seed=seed + k
        )
        shift = np.array([0.0, 0.25 * k, 0.0]) + rng.normal(0.0, 0.05, 3)
        parts.append((pts + shift, lab + 2 * k, [m + shift for m in mids], geo))
    pts = np.concatenate([p[0] for p in parts])
    lab = np.concatenate([p[1] for p in parts])
    mids = [m for p in parts for m in p[2]]
    geo = np.concatenate([p[3] for p in parts])
    ns = HW / 3
    got = merge_fragments(pts, lab, mids, geo, node_spacing=ns)
    kept = []
    real = fr.pairs_within_reach
    monkeypatch.setattr(fr, "pairs_within_reach", lambda ends, **kw: kept.append(real(ends, **kw)) or kept[-1])
    merge_fragments(pts, lab, mids, geo, node_spacing=ns)
    assert 0 < sum(map(len, kept[0])) < len(mids) * (len(mids) - 1)  # it drops pairs, and keeps some
    monkeypatch.setattr(fr, "pairs_within_reach", lambda ends, **kw: [list(range(len(ends)))] * len(ends))
    ref = merge_fragments(pts, lab, mids, geo, node_spacing=ns)
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[2], ref[2])
    assert len(got[1]) == len(ref[1]) and all(np.array_equal(a, b) for a, b in zip(got[1], ref[1]))
