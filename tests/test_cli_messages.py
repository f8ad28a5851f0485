"""Messages a user reads (issue 29): each warning once, ranges named, columns said, a second pass said.

Each test checks the exact text a user sees: the command's stderr and stdout (a subprocess,
as the ``laiflow`` command prints them), result.json, or the info line of the reader.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import laiflow
from laiflow.io import read
from laiflow.synth import make_scene
from laiflow.testing.shapes import in_a_pot

SCALE_ONLY = {
    "laiflow": 1,
    "name": "scale-only",
    "stages": [{"type": "ground.ransac_plane"}, {"type": "scale.plant_height"}],
}


def run(points, *args, **kw):
    return laiflow.run(points, *args, progress=False, **kw)


@pytest.fixture(scope="module")
def plant():
    """(metric points, labels, truth) of one V-stage plant on soil (~15 k points, z up)."""
    s = make_scene(layout="row", n_plants=1, seed=3, density=0.1, transform=False)
    return s.cloud.input_points, s.labels, s.truth


def _laiflow(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run(
        [sys.executable, "-m", "laiflow", *args], capture_output=True, text=True, env=env, timeout=300, check=False
    )


def _write_xyz(path: Path, table: np.ndarray, header: str | None = None) -> Path:
    lines = ([header] if header else []) + [" ".join(f"{v:.6f}" for v in row) for row in table]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_warning_is_printed_once_on_stderr_and_counted_in_the_summary(plant, tmp_path):
    pts, _, truth = plant
    cloud = _write_xyz(tmp_path / "plant.xyz", pts, header="x y z")
    flow = tmp_path / "scale-only.yaml"
    flow.write_text(yaml.safe_dump(SCALE_ONLY))
    done = _laiflow("run", str(cloud), "--flow", str(flow), "--plant-height", "25", "--out", str(tmp_path / "o"))
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "o" / "result.json").read_text())
    messages = [w["message"] for w in result["warnings"]]
    assert messages[0] == (
        "--plant-height 25 m is outside 0.03-4 m, the height of maize from seedling to tall hybrid; "
        f"implied scale {result['scale_m_per_unit']:.6g} m/unit: give the height in metres"
    )
    assert result["scale_m_per_unit"] == pytest.approx(25 / truth["tallest_plant_height_m"], rel=0.01)
    for m in messages:  # each once, on stderr, and not again on stdout
        assert done.stderr.count(m) == 1 and m not in done.stdout
    assert f"{len(messages)} warnings (logged as they arose; listed in result.json)" in done.stdout.splitlines()


def test_a_seedling_at_its_right_scale_is_plausible(plant):
    """A real 8.6 cm seedling at the right scale was "implausible for corn"; V1-V2 maize is 5-15 cm."""
    pts, _, truth = plant
    k = 0.086 / truth["tallest_plant_height_m"]
    res = run(pts * k, SCALE_ONLY, plant_height=0.086)
    assert not [w for w in res.warnings if w["code"] == "scale_implausible"], res.warnings
    assert res.flow_data.scale_m_per_unit == pytest.approx(1.0, rel=0.02)


def test_an_implausible_scale_names_the_ranges_it_checks(plant):
    pts, _, _ = plant
    res = run(pts * 1000.0, SCALE_ONLY)  # millimetres read as metres
    (msg,) = [w["message"] for w in res.warnings if w["code"] == "scale_implausible"]
    height = res.flow_data.metrics["reconstructed_height_units"]
    spacing_mm = res.flow_data.spacing_m * 1000
    assert msg == (
        f"with scale 1 m/unit the tallest plant is {height:.4g} m (outside 0.03-4 m, maize from seedling to tall "
        f"hybrid) and the point spacing {spacing_mm:.3g} mm (outside 0.01-30 mm), which is implausible for maize; "
        "pass --plant-height or --scale"
    )


def test_a_guessed_fourth_column_is_said_in_one_line(plant, tmp_path):
    pts, _, truth = plant
    table = np.column_stack([pts[:2000], np.arange(2000) % 7])
    path = _write_xyz(tmp_path / "plot.xyz", table)
    said = (
        "no header line: read columns 1-3 as x, y, z, column 4 as label (integers); add a header line to override "
        "(this guess as a header: 'x y z label')"
    )
    cloud = read(path)
    assert cloud.meta["notes"] == [said] and cloud.meta["columns"] == said
    res = run(path, SCALE_ONLY, plant_height=truth["tallest_plant_height_m"])
    assert [w["message"] for w in res.warnings if w["stage"] == "read"] == [said]
    assert res.data["input"]["columns"] == said


def test_named_columns_are_said_at_info_level(tmp_path, caplog):
    path = _write_xyz(tmp_path / "named.xyz", np.array([[0, 0, 0, 1, 0.5], [1, 1, 1, 2, 0.25]]), "x y z label w")
    with caplog.at_level(logging.INFO, logger="laiflow"):
        cloud = read(path)
    line = "header line: read x, y, z as x, y, z; label, w as per-point fields"
    assert cloud.meta["notes"] == [] and cloud.meta["columns"] == line
    assert [r.getMessage() for r in caplog.records if r.levelno == logging.INFO] == [
        f"read {path}: 2 points (xyz); {line}"
    ]


def test_a_second_pass_is_said_and_leaf_ids_stay_contiguous(plant, caplog):
    pts, labels, truth = plant
    cloud, _ = in_a_pot(pts, labels["cls"], rng=np.random.default_rng(0))
    with caplog.at_level(logging.INFO, logger="laiflow"):
        res = run(cloud, plant_height=truth["tallest_plant_height_m"], up="z")
    said = [r.getMessage() for r in caplog.records if r.getMessage().startswith("second pass:")]
    assert len(said) == 1 and said[0].endswith("running the flow 'laiflow' again with the soil at that foot")
    passes = res.data["passes"]
    assert passes["n"] == 2 and passes["reason"] == "pot" and passes["pot_points"] > 0 and passes["first_pass_s"] > 0
    (pot,) = [w["message"] for w in res.warnings if w["code"] == "pot"]
    assert pot.endswith("(no pot there? --set plants.stems.below_foot_spacing=null runs the flow once)")
    ids = [leaf["id"] for leaf in res.data["leaves"]]
    assert ids == list(range(len(ids)))
    lid = np.asarray(res.cloud.leaf_id)
    assert sorted(np.unique(lid[lid >= 0]).tolist()) == ids


def test_one_pass_is_said_in_result_json(plant):
    pts, _, truth = plant
    res = run(pts, SCALE_ONLY, plant_height=truth["tallest_plant_height_m"])
    assert res.data["passes"] == {"n": 1, "reason": None}


def test_no_warning_hint_names_a_library_argument():
    """Hints name CLI options or ``--set STAGE.PARAM=...``, never a Python argument such as ``up_hint``."""
    root = Path(laiflow.__file__).parent
    said = [p for p in root.rglob("*.py") if "pass up_hint" in p.read_text() or "of up_hint among" in p.read_text()]
    assert said == []
