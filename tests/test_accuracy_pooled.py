"""benchmarks/accuracy_pooled.py: pooling accuracy pages of disjoint seed sets (no flow runs)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture()
def pooled():
    sys.path.insert(0, str(BENCH))
    try:
        import accuracy_pooled
    finally:
        sys.path.remove(str(BENCH))
    return accuracy_pooled


def _row(layout, seed, total, recall=1.0):
    return {
        "layout": layout,
        "seed": seed,
        "total_area_error": total,
        "median_leaf_error": 0.04,
        "leaf_recall": recall,
        "leaf_precision": 1.0,
        "lai_error": 0.03,
        "scale_error": 0.005,
        "n_plants": 1,
        "n_plants_true": 1,
    }


def _page(path, rows):
    path.write_text(json.dumps({"rows": rows, "real": []}))
    return str(path)


def test_pooled_means_and_each_set_against_the_targets(pooled, tmp_path):
    a = _page(
        tmp_path / "a.json", [_row("exp1", s, 0.02) for s in range(5)] + [_row("exp2", s, 0.01) for s in range(5)]
    )
    b = _page(
        tmp_path / "b.json",
        [_row("exp1", s, 0.05) for s in range(5, 10)] + [_row("exp2", s, 0.01, 0.8) for s in range(5, 10)],
    )
    out = tmp_path / "pooled.md"
    assert pooled.main([a, b, "--out", str(out)]) == 0
    text = out.read_text()
    exp1 = next(line for line in text.splitlines() if line.startswith("| exp1 "))
    exp2 = next(line for line in text.splitlines() if line.startswith("| exp2 "))
    # exp1: 2 % and 5 % sets pool to 3.5 %, over the 3 % target; exp2 fails on recall (90 % mean)
    assert "3.5 %" in exp1 and "2.0 % / 5.0 %" in exp1 and "**not met**" in exp1
    assert "| 90.0 % |" in exp2 and "| met |" in exp2  # 90 % recall is the target itself


def test_a_seed_in_two_pages_is_refused(pooled, tmp_path, capsys):
    a = _page(tmp_path / "a.json", [_row("exp1", 0, 0.02)])
    b = _page(tmp_path / "b.json", [_row("exp1", 0, 0.03)])
    with pytest.raises(SystemExit, match="exp1 seed 0 is in both"):
        pooled.main([a, b, "--out", str(tmp_path / "p.md")])
    assert not (tmp_path / "p.md").exists()
