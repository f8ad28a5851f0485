"""benchmarks/bench.py: how repeated runs of one measurement become the one reported (no flow runs)."""

from __future__ import annotations

import pytest


@pytest.fixture()
def bench(benchmark_module):
    return benchmark_module("bench")


def _run(seconds, peak, stages, som):
    return {
        "seconds": seconds,
        "peak_mb": peak,
        "stages": stages,
        "n_points": 10,
        "som_ms": som,
        "som_frame_ms": [s / 2 for s in som],
        "som_outline_ms": [s / 4 for s in som],
        "som_lattice_ms": [s / 4 for s in som],
    }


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


def _series(ns, floor, stages):
    """Rows of a series: laiflow's stage seconds and the floor's seconds at each size."""
    return [
        {"laiflow": {"n_points": n, "stages": {s: ts[i] for s, ts in stages.items()}}, "floor": {"seconds": floor[i]}}
        for i, n in enumerate(ns)
    ]


def test_stages_are_judged_against_the_floor_when_it_grows_faster_than_n_log_n(bench):
    ns = [100_000, 1_000_000]
    # floor exponent 1.3; "a" grows like it, "b" at 1.4 (faster than the floor by more than the allowance)
    rows = _series(ns, [1.0, 10**1.3], {"a": [0.5, 0.5 * 10**1.3], "b": [0.5, 0.5 * 10**1.4]})
    g = bench._growth(rows, ["a", "b"])
    assert g["floor"] == pytest.approx(1.3) and g["bound"] == pytest.approx(1.3 + bench.ALLOWANCE)
    assert g["worst"] == "b" and g["exponent"] == pytest.approx(1.4) and not g["met"]
    assert bench._growth(rows, ["a"])["met"]
    assert "**not met**" in bench._growth_line(g, "here", lambda f: "met" if f else "**not met**")


def test_a_floor_slower_than_n_log_n_does_not_lower_the_bound(bench):
    ns = [100_000, 1_000_000]
    rows = _series(ns, [1.0, 10**0.9], {"a": [1.0, 10**1.1]})
    g = bench._growth(rows, ["a"])
    assert g["bound"] == pytest.approx(g["nlogn"] + bench.ALLOWANCE) and g["nlogn"] > 1.0
    assert g["met"]  # 1.1 is within N log N's 1.08 + 0.05, though 0.2 over this floor


def test_stages_too_short_to_time_are_not_judged(bench):
    ns = [100_000, 1_000_000]
    # "tiny" grows at 2 but never takes 0.1 s: timer noise, listed as not judged
    rows = _series(ns, [1.0, 10.0], {"tiny": [1e-5, 1e-3], "a": [0.2, 0.2 * 10**1.1]})
    g = bench._growth(rows, ["tiny", "a"])
    assert g["worst"] == "a" and g["skipped"] == ["tiny"] and g["met"]
    assert "not judged" in bench._growth_line(g, "here", str) and "tiny" in bench._growth_line(g, "here", str)
    none = bench._growth(_series(ns, [1.0, 10.0], {"tiny": [1e-5, 1e-3]}), ["tiny"])
    assert none["worst"] is None and none["met"]
    table = bench._stage_table(rows, ["tiny", "a"])
    assert any(line.startswith("| tiny |") and "not judged" in line for line in table)
    assert any(line.startswith("| a |") and "| 1.10 | +0.10 |" in line for line in table)
    zero = bench._stage_table(_series(ns, [1.0, 10.0], {"zero": [0.0, 0.0], "a": [0.2, 2.0]}), ["zero", "a"])
    assert any(line.startswith("| zero |") and "timed as 0 s" in line and "nan" not in line for line in zero)


def test_the_hand_written_per_leaf_section_survives_a_new_page(bench):
    old = "# P\n\n## A\n\nold a\n\n## Per-leaf estimator time\n\nms table\n\n## Seconds per stage\n\nold\n"
    new = "# P\n\n## A\n\nnew a\n\n## Seconds per stage\n\nnew\n"
    out = bench.keep_section(new, old, bench.PER_LEAF_SECTION)
    assert out == "# P\n\n## A\n\nnew a\n\n## Per-leaf estimator time\n\nms table\n\n## Seconds per stage\n\nnew\n"
    assert bench.keep_section(new, "# P\n", bench.PER_LEAF_SECTION) == new
    # the last section of the old page, and a new page without the anchor
    last = bench.keep_section("# P\n", "# P\n\n## Per-leaf estimator time\n\nms\n", bench.PER_LEAF_SECTION)
    assert last == "# P\n\n## Per-leaf estimator time\n\nms\n"


def test_every_hand_written_section_survives_in_order(bench):
    old = (
        "# P\n\n## Per-leaf estimator time\n\nms\n\n## Seconds per stage\n\nold\n\n"
        "## Field plots of 30 and 200 plants\n\nplots\n"
    )
    page = "# P\n\n## Seconds per stage\n\nnew\n"
    for heading in bench.KEPT_SECTIONS:
        page = bench.keep_section(page, old, heading)
    assert page == (
        "# P\n\n## Per-leaf estimator time\n\nms\n\n## Field plots of 30 and 200 plants\n\nplots\n\n"
        "## Seconds per stage\n\nnew\n"
    )
