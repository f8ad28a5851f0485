"""One compiled pass over a cloud's rows: the same heights and soil as the numpy gathers it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.geometry.scale.cloud_pass import grouped_heights, soil_in_marked_cells


def _cloud(rng, n=20000):
    pts = rng.normal(0.0, 1.0, (n, 3)) * [2.0, 3.0, 0.5]
    cls = rng.integers(0, 5, n).astype(np.uint8)
    return pts, cls


@pytest.mark.parametrize("ids", ["dense", "sparse", "int64"])
def test_grouped_heights_are_each_groups_rows_in_cloud_order(ids):
    rng = np.random.default_rng(3)
    pts, cls = _cloud(rng)
    group = rng.integers(-1, 7, len(pts)).astype(np.int32)
    group[group == 4] = -1  # an id with no rows
    if ids == "sparse":
        group = np.where(group >= 0, group.astype(np.int64) * 1_000_000_007, -5)
    elif ids == "int64":
        group, cls = group.astype(np.int64), cls.astype(np.int64)
    normal = np.array([0.2, -0.1, 0.97]) / np.linalg.norm([0.2, -0.1, 0.97])
    got_ids, h, starts = grouped_heights(pts, cls, group, (2, 1), normal=normal, offset=0.3, scale=0.01)
    counted = (group >= 0) & ((cls == 2) | (cls == 1))
    present = np.unique(group[counted])
    assert set(present) <= set(got_ids.tolist()) and np.all(np.diff(got_ids) > 0)
    assert starts[0] == 0 and starts[-1] == counted.sum() == len(h)
    for k, g in enumerate(got_ids):
        rows = np.flatnonzero(counted & (group == g))  # in cloud order
        assert h[starts[k] : starts[k + 1]] == pytest.approx((pts[rows] @ normal + 0.3) * 0.01, rel=0, abs=1e-15)
    if ids == "sparse":
        assert len(got_ids) == len(present)


def test_grouped_heights_of_no_counted_rows_are_empty():
    pts = np.zeros((5, 3))
    ids, h, starts = grouped_heights(
        pts, np.zeros(5, np.uint8), np.full(5, -1), (2, 1), normal=[0, 0, 1], offset=0, scale=1
    )
    assert len(ids) == 0 and len(h) == 0 and list(starts) == [0]
    with pytest.raises(ValueError, match="differ in length"):
        grouped_heights(pts, np.zeros(4, np.uint8), np.zeros(5, int), (2, 1), normal=[0, 0, 1], offset=0, scale=1)


def test_soil_in_marked_cells_keeps_the_soil_in_those_cells_only():
    rng = np.random.default_rng(5)
    pts, cls = _cloud(rng)
    basis = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    mark = rng.random((8, 9)) < 0.3
    lo, cell, scale = np.array([-3.0, -4.0]), 0.7, 2.0
    plan, h = soil_in_marked_cells(
        pts, cls, 0, scale=scale, basis=basis, normal=[0, 0, 1], offset=-0.1, lo=lo, cell=cell, mark=mark
    )
    m = pts * scale @ basis.T
    ij = np.floor((m - lo) / cell)
    inside = (ij >= 0).all(1) & (ij[:, 0] < 8) & (ij[:, 1] < 9)
    want = np.zeros(len(pts), bool)
    want[inside] = mark[ij[inside, 0].astype(int), ij[inside, 1].astype(int)]
    want &= cls == 0
    assert 100 < want.sum() < (cls == 0).sum()
    assert plan == pytest.approx(m[want], abs=1e-15)
    assert h == pytest.approx((pts[want, 2] - 0.1) * scale, abs=1e-15)
