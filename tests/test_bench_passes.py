"""benchmarks/bench.py: how repeated runs of one measurement become the one reported (no flow runs)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture()
def bench():
    sys.path.insert(0, str(BENCH))
    try:
        import bench
    finally:
        sys.path.remove(str(BENCH))
    return bench


def _run(seconds, peak, stages, som):
    return {"seconds": seconds, "peak_mb": peak, "stages": stages, "n_points": 10, "som_ms": som,
            "som_frame_ms": [s / 2 for s in som], "som_outline_ms": [s / 4 for s in som], "som_lattice_ms": [s / 4 for s in som]}


def test_each_time_is_its_own_fastest_and_memory_the_largest(bench):
    slow_a = _run(2.0, 100.0, {"a": 1.0, "b": 0.9}, [1.0, 6.0, 3.0])
    slow_b = _run(1.5, 140.0, {"a": 1.3, "b": 0.2}, [2.0, 4.0, 3.5])
    best = bench._fastest([slow_a, slow_b])
    assert best["seconds"] == 1.5 and best["seconds_runs"] == [2.0, 1.5]
    assert best["stages"] == {"a": 1.0, "b": 0.2}
    assert best["peak_mb"] == 140.0
    assert best["som_ms"] == [1.0, 4.0, 3.0]
    assert best["som_frame_ms"] == [0.5, 2.0, 1.5]
    # the inputs are not changed
    assert slow_a["stages"] == {"a": 1.0, "b": 0.9} and slow_b["som_ms"] == [2.0, 4.0, 3.5]


def test_per_leaf_lists_of_different_runs_are_not_mixed(bench):
    """Were the leaves not the same in every run, the fastest run's own list is kept."""
    best = bench._fastest([_run(2.0, 1.0, {"a": 1.0}, [1.0, 1.0]), _run(1.0, 1.0, {"a": 2.0}, [5.0, 6.0, 7.0])])
    assert best["som_ms"] == [5.0, 6.0, 7.0] and best["stages"] == {"a": 1.0}


def test_one_run_is_reported_as_it_is(bench):
    run = _run(3.0, 50.0, {"a": 1.0}, [2.0])
    best = bench._fastest([run])
    assert {k: best[k] for k in run} == run and best["seconds_runs"] == [3.0]
