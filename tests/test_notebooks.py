"""The notebooks: stored without outputs, parameterised, and executed small by papermill."""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from laiflow.report import execute_notebook, notebook_parameters, report_notebook

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").rglob("*.ipynb")) + [report_notebook()]


def _outputs(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name if p.parent.name != "reports" else "reports/" + p.name)
def test_stored_without_outputs_and_with_a_parameters_cell(path):
    nb = nbformat.read(path, 4)
    nbformat.validate(nb)
    assert not _outputs(nb), "strip the outputs before committing"
    assert all(c.get("execution_count") is None for c in nb.cells if c.cell_type == "code")
    tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1 and notebook_parameters(path)
    assert nb.metadata["kernelspec"]["name"] == "python3"


def test_one_source_of_truth_for_the_report_notebook():
    pointer = nbformat.read(ROOT / "notebooks" / "reports" / "cloud_report.ipynb", 4)
    shipped = nbformat.read(report_notebook(), 4)
    assert "laiflow/notebooks/cloud_report.ipynb" in pointer.cells[0].source
    assert len(pointer.cells) < len(shipped.cells) // 3  # a pointer, not a copy


def _run(name: str, tmp_path: Path, **params) -> nbformat.NotebookNode:
    out = tmp_path / f"{Path(name).stem}.out.ipynb"
    execute_notebook(ROOT / "notebooks" / name, out, params, label=name, cwd=tmp_path)
    nb = nbformat.read(out, 4)
    assert not [o for o in _outputs(nb) if o.output_type == "error"]
    return nb


def _images(nb) -> int:
    return sum("image/png" in o.get("data", {}) for o in _outputs(nb))


def _html(nb) -> str:
    return "".join(o.get("data", {}).get("text/html", "") for o in _outputs(nb))


def test_quickstart_runs_small(tmp_path):
    nb = _run(
        "01_quickstart.ipynb",
        tmp_path,
        layout="exp1",
        density=0.15,
        seed=4,
        image_width=400,
        image_height=300,
        work_dir=str(tmp_path / "w"),
    )
    assert _images(nb) == 7  # classes, leaves, skeleton x2, lattices, grid, bars
    assert "against the scene" in _html(nb)
    assert json.loads((tmp_path / "w" / "result.json").read_text())["n_leaves"] >= 1


@pytest.mark.slow
def test_paper_experiments_run_small(tmp_path):
    nb = _run(
        "02_paper_experiments.ipynb",
        tmp_path,
        layouts=["exp1", "exp3"],
        seed=2,
        density=0.15,
        image_width=400,
        image_height=300,
    )
    html = _html(nb)
    assert "Table I" in html and "Table II" in html
    assert "6.59" in html and "6.57" in html and "1.6954" in html  # the paper's numbers beside
    assert _images(nb) == 3


def test_compare_estimators_runs_small(tmp_path):
    from laiflow.report.estimators import compare_area_flow

    nb = _run(
        "03_compare_estimators.ipynb", tmp_path, layout="exp1", density=0.15, seed=6, work_dir=str(tmp_path / "w")
    )
    html = _html(nb)
    for stage in compare_area_flow()["stages"]:
        if isinstance(stage, dict) and stage["type"].startswith("area."):
            assert f">{stage['id']}<" in html
    assert "median leaf error" in html
