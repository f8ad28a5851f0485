"""Smoke run of benchmarks/bench.py (``pytest -m bench``; not part of ``make test``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = pytest.mark.bench


def test_bench_quick_writes_a_report_with_ratios_to_the_floor(tmp_path, benchmark_module):
    bench = benchmark_module("bench")
    out = tmp_path / "performance.md"
    assert bench.main(["--quick", "--sizes", "100k", "--out", str(out), "--batch", "0"]) == 0
    text = out.read_text()
    assert "laiflow / floor" in text and "## SOM per leaf" in text
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    (row,) = rows
    assert row["floor"]["seconds"] > 0 and row["laiflow"]["seconds"] > row["floor"]["seconds"] * 0.5
    assert row["laiflow"]["n_leaves"] > 10
    assert len(row["laiflow"]["som_ms"]) == len(row["laiflow"]["som_lattice_ms"]) > 10
    err = abs(row["laiflow"]["leaf_area_m2"] - row["truth_area_m2"]) / row["truth_area_m2"]
    assert err < 0.2


def test_the_field_series_lays_plots_side_by_side_at_one_density(tmp_path, benchmark_module):
    bench = benchmark_module("bench")
    import laiflow
    from laiflow.synth import make_scene

    truth = bench.write_field(3, tmp_path / "field.ply", seed=4, density=0.1)
    tiles = [make_scene(layout="exp6", seed=4 + i, density=0.1, transform=False) for i in range(3)]
    cloud = laiflow.read(tmp_path / "field.ply")
    assert len(cloud) == truth["n_points"] == sum(len(t.cloud) for t in tiles)
    assert truth["total_leaf_area_m2"] == pytest.approx(sum(t.truth["total_leaf_area_m2"] for t in tiles))
    assert truth["tallest_plant_height_m"] == max(t.truth["tallest_plant_height_m"] for t in tiles)
    # two plots per row of the grid, 0.5 m apart: the field is wider than any plot, and all soil is at z = 0
    widths = [np.ptp(t.metric_points()[:, 0]) for t in tiles]
    assert np.ptp(cloud.points[:, 0]) == pytest.approx(widths[0] + widths[1] + 0.5, rel=1e-6)
    assert abs(np.median(cloud.points[:, 2])) < 0.05
