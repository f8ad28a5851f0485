"""benchmarks/accuracy.py: the page it renders from measured rows (no flow runs)."""

from __future__ import annotations

import argparse

import pytest


@pytest.fixture(scope="module")
def accuracy(benchmark_module):
    return benchmark_module("accuracy")


def _row(family, name, total, recall=1.0, leaf=0.02, perfect_leaf=0.02, perfect_total=0.01, **extra):
    full = {
        "total_signed": total,
        "total_true_scale": total,
        "well_segmented": total,
        "unmatched_share": 0.0,
        "projected_signed": 0.0,
        "lai_signed": total,
        "scale_signed": 0.0,
        "median_leaf_error": leaf,
        "leaf_recall": recall,
        "leaf_precision": recall,
        "n_plants": 1,
        "n_plants_true": 1,
        "interval_covered": 4,
        "interval_leaves": 5,
    }
    perfect = {
        "estimators": {
            "leaf_surface": {
                "median_leaf_error": perfect_leaf,
                "total_true_scale": perfect_total,
                "small_median": float("nan"),
            }
        },
        "interval_covered": 8,
        "interval_leaves": 10,
        "interval_level": 0.8,
    }
    return {
        "family": family,
        "name": name,
        "args": {"seed": 1},
        "n_points": 1000,
        "full": full,
        "perfect": perfect,
        **extra,
    }


def test_page_leads_with_test_families_and_reports_the_worst(accuracy):
    res = {
        "command": "python benchmarks/accuracy.py",
        "flow": "laiflow",
        "commit": "abc",
        "primary": "area.leaf_surface",
        "estimators": ["area.leaf_surface"],
        "families": [
            _row("tune", "exp1-s0", 0.01),
            _row("test-shape", "a", 0.01),
            _row("test-shape", "b", -0.12, recall=0.5),
        ],
        "perturb": [_row("perturb", "p", 0.02, axis="noise", level="x2", level_label="noise: x2")],
        "real": [],
        "seconds": 60.0,
    }
    text = accuracy.render(res, argparse.Namespace(), 60.0)
    summary = text[text.index("## Summary") : text.index("## Where the error")]
    lines = [ln for ln in summary.splitlines() if ln.startswith("| `") or ln.startswith("| perturbation")]
    assert lines[0].startswith("| `test-shape` | 2 | -12.0 % |")  # the worst scene, signed
    assert "**no**" in lines[0] and "50.0 %" in lines[0]
    assert lines[-1].startswith("| `tune` (constants chosen here) | 1 | +1.0 %") and "| yes |" in lines[-1]
    assert "paper's error" not in text  # no comparison with the paper's own scenes
    assert "## Leaf-area intervals: measured coverage (nominal 80 %)" in text
    assert "| `test-shape` | 16 / 20 | 80.0 % | 8 / 10 | 80.0 % |" in text
    assert "Worst level per axis (total, signed): noise +2.0 %." in text
