"""Smoke run of benchmarks/bench.py (``pytest -m bench``; not part of ``make test``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.bench
BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def test_bench_quick_writes_a_report_with_ratios_to_the_floor(tmp_path):
    sys.path.insert(0, str(BENCH))
    try:
        import bench
    finally:
        sys.path.remove(str(BENCH))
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
