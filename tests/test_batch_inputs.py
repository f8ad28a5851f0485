"""laiflow batch without a cluster: expanding inputs, the heights CSV, names, summary."""

from __future__ import annotations

from pathlib import Path

import pytest

from laiflow.batch.inputs import expand_inputs, output_names, plan_inputs, read_heights_csv
from laiflow.batch.summary import BatchSummary, InputOutcome, write_summary
from laiflow.errors import InputError, UsageError


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    for rel in ["a/p1.ply", "a/p2.laz", "a/notes.md", "a/sub/p3.csv", "b/p1.ply", "b/x.PCD"]:
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(b"x")
    (tmp_path / "empty").mkdir()
    return tmp_path


def names(pairs):
    return [p.name for _, p in pairs]


@pytest.mark.parametrize(
    "items, recursive, expected",
    [
        (["a"], False, ["p1.ply", "p2.laz"]),
        (["a"], True, ["p1.ply", "p2.laz", "p3.csv"]),
        (["a/*.ply", "b/*"], False, ["p1.ply", "p1.ply", "x.PCD"]),
        (["a/**/*.csv"], True, ["p3.csv"]),
        (["a/notes.md"], False, ["notes.md"]),  # a file given by name is taken as it is
        (["a/p1.ply", "a", "a/p1.ply"], False, ["p1.ply", "p2.laz"]),  # duplicates dropped
    ],
)
def test_expand_inputs(tree, monkeypatch, items, recursive, expected):
    monkeypatch.chdir(tree)
    pairs = expand_inputs(items, recursive=recursive)
    assert names(pairs) == expected
    assert all(p.is_absolute() and p.is_file() for _, p in pairs)


def test_expand_inputs_lists_every_problem(tree, monkeypatch):
    monkeypatch.chdir(tree)
    with pytest.raises(InputError) as exc:
        expand_inputs(["a", "missing.ply", "empty", "b/*.las"])
    msg = str(exc.value)
    assert "3 input problem(s)" in msg and "'missing.ply' does not exist" in msg
    assert "folder 'empty' holds no point-cloud file" in msg and "'b/*.las' matches no" in msg
    assert "\n" not in msg
    with pytest.raises(UsageError):
        expand_inputs([])


def test_output_folder_is_not_an_input(tree, monkeypatch):
    monkeypatch.chdir(tree)
    (tree / "a" / "out" / "p1").mkdir(parents=True)
    (tree / "a" / "out" / "p1" / "segmented.ply").write_bytes(b"x")
    assert names(expand_inputs(["."], recursive=True, exclude="a/out")) == [
        "p1.ply",
        "p2.laz",
        "p3.csv",
        "p1.ply",
        "x.PCD",
    ]
    assert "segmented.ply" in names(expand_inputs(["."], recursive=True))
    assert names(expand_inputs(["a/out/p1/segmented.ply"], exclude="a/out")) == ["segmented.ply"]  # named: kept


def test_output_names_disambiguate_equal_stems_stably(tmp_path):
    paths = [tmp_path / "a" / "plot.ply", tmp_path / "b" / "plot.ply", tmp_path / "c" / "Plot.las", tmp_path / "d.ply"]
    got = output_names(paths)
    assert len(set(n.casefold() for n in got)) == 4 and got[3] == "d"
    assert all(n.lower().startswith("plot-") for n in got[:3])
    # A file keeps its name whatever else is in the batch (resuming finds its folder).
    assert output_names([paths[1], paths[0]]) == [got[1], got[0]]
    assert output_names([paths[0]]) == ["plot"]


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "text, match",
    [
        ("name,plant_height_m\na,1\n", "needs a header with columns input"),
        ("input,height\na,1\n", "needs a header"),
        ("input,plant_height_m\na,tall\n", "line 2: plant_height_m 'tall' is not a positive number"),
        ("input,plant_height_m\na,-1\n", "is not a positive number"),
        ("input,plant_height_m\na,nan\n", "is not a positive number"),
        ("input,plant_height_m\na,1\na,2\n", "line 3: input 'a' is listed twice"),
        ("input,plant_height_m,scale_m_per_unit\na,1,0.001\n", "exactly one of"),
        ("input,plant_height_m,scale_m_per_unit\na,,\n", "exactly one of"),
        ("input,plant_height_m\n", "no rows"),
    ],
)
def test_heights_csv_errors(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        read_heights_csv(write(tmp_path / "h.csv", text))


def test_heights_csv_values_and_bom(tmp_path):
    text = "\ufeffInput, Plant_Height_m ,scale_m_per_unit\nplots/a.ply,1.85,\nb.ply,,0.001\n\n"
    assert read_heights_csv(write(tmp_path / "h.csv", text)) == {
        "plots/a.ply": ("plant_height", 1.85),
        "b.ply": ("scale", 0.001),
    }
    with pytest.raises(InputError, match="cannot read"):
        read_heights_csv(tmp_path / "nope.csv")


def test_plan_inputs_matches_heights_by_path_or_name(tree, monkeypatch):
    monkeypatch.chdir(tree)
    csv_path = write(tree / "h.csv", "input,plant_height_m\na/p1.ply,1.5\np2.laz,2.0\nb/p1.ply,1.1\n")
    plan = plan_inputs(["a", "b/p1.ply"], heights_csv=csv_path)
    assert [(b.path.name, b.plant_height, b.scale) for b in plan] == [
        ("p1.ply", 1.5, None),
        ("p2.laz", 2.0, None),
        ("p1.ply", 1.1, None),
    ]
    assert len({b.name for b in plan}) == 3
    # Keys relative to the CSV's folder match from anywhere.
    monkeypatch.chdir(tree / "a")
    assert [b.plant_height for b in plan_inputs([str(tree / "a" / "p1.ply")], heights_csv=csv_path)] == [1.5]
    monkeypatch.chdir(tree)
    with pytest.raises(InputError, match=r"no row for 2 input\(s\): b/x.PCD, a/sub/p3.csv"):
        plan_inputs(["b/x.PCD", "a/sub/p3.csv", "a/p1.ply"], heights_csv=csv_path)
    names_only = write(tree / "n.csv", "input,scale_m_per_unit\np1.ply,0.01\n")
    with pytest.raises(InputError, match="no row"):
        plan_inputs(["a/p2.laz"], heights_csv=names_only)
    assert [b.scale for b in plan_inputs(["b/p1.ply"], heights_csv=names_only)] == [0.01]
    with pytest.raises(UsageError, match="not several"):
        plan_inputs(["a"], plant_height=1.0, heights_csv=csv_path)


@pytest.mark.parametrize(
    "statuses, codes, expected",
    [
        (["ok", "skipped"], [0, 0], 0),
        (["ok", "failed"], [0, 2], 2),
        (["failed", "failed"], [1, 2], 2),
        (["failed", "ok"], [1, 0], 1),
        (["ok", "pending"], [0, 0], 1),
    ],
)
def test_exit_code(tmp_path, statuses, codes, expected):
    outs = [
        InputOutcome(f"i{k}", str(tmp_path / f"i{k}"), status=s, exit_code=c)
        for k, (s, c) in enumerate(zip(statuses, codes))
    ]
    assert BatchSummary(tmp_path, "f", outs).exit_code == expected


def test_summary_files(tmp_path):
    outs = [
        InputOutcome("a.ply", "o/a", status="ok", seconds=1.23456, numbers={"lai": 2.5, "n_plants": 3, "flow": "f"}),
        InputOutcome("b,c.ply", "o/b", status="failed", error="InputError", reason='bad "header"', exit_code=2),
        InputOutcome("d.ply", "o/d"),
    ]
    s = BatchSummary(tmp_path, "f", outs)
    write_summary(s)
    import csv

    rows = list(csv.DictReader(s.summary_csv.open()))
    assert [r["status"] for r in rows] == ["ok", "failed", "pending"]
    assert rows[0]["lai"] == "2.5" and rows[0]["seconds"] == "1.235" and rows[1]["input"] == "b,c.ply"
    errs = list(csv.DictReader(s.errors_csv.open()))
    assert errs == [{"input": "b,c.ply", "error": "InputError", "reason": 'bad "header"', "output": "o/b"}]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["errors.csv", "summary.csv"]  # no temporary left
    assert "1 ok, 1 failed, 0 skipped" in s.line()


def test_folders_skip_synth_truth_label_files(tmp_path):
    import numpy as np

    from laiflow.batch.inputs import expand_inputs

    np.savez(tmp_path / "scene.truth.npz", leaf_id=np.zeros(3))
    (tmp_path / "scene.truth.json").write_text("{}")
    np.save(tmp_path / "scene.npy", np.zeros((4, 3)))
    assert [p.name for _, p in expand_inputs([tmp_path])] == ["scene.npy"]
