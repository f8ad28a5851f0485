"""laiflow report: parameters checked, failing cells as one line, two scenes -> two pages and an index."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import nbformat
import pytest

from laiflow.errors import LaiflowError, UsageError
from laiflow.report import (
    ReportEntry,
    check_parameters,
    ensure_kernel,
    execute_notebook,
    index_html,
    notebook_parameters,
    report_notebook,
)
from laiflow.report.cli import add_report_parser, cmd_report, parse_params


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="laiflow")
    add_report_parser(p.add_subparsers(dest="command"))
    return p


def test_shipped_notebook_declares_its_parameters():
    path = report_notebook()
    assert path.is_file() and path.parent.name == "notebooks" and path.parent.parent.name == "laiflow"
    params = notebook_parameters(path)
    for name in ("input_path", "out_dir", "flow", "plant_height", "scale", "up", "overrides", "seed", "image_width"):
        assert name in params
    # defaults as the notebook's source text
    assert params["flow"] == '"laiflow"' and params["plant_height"] == "None" and params["overrides"] == "[]"


def test_unknown_parameter_is_an_error_naming_it():
    check_parameters(report_notebook(), {"plant_height": 1.0, "scale": None})
    with pytest.raises(UsageError, match="plant_heigth") as exc:
        check_parameters(report_notebook(), {"plant_heigth": 1.0})
    assert "\n" not in str(exc.value) and "plant_height" in str(exc.value)


def test_unknown_param_on_the_command_line_stops_before_any_run(tmp_path):
    a = _parser().parse_args(["report", str(tmp_path / "x.ply"), "--param", "colour=red", "--out", str(tmp_path / "o")])
    with pytest.raises(UsageError, match="colour"):
        cmd_report(a)
    assert not (tmp_path / "o" / "x").exists()


@pytest.mark.parametrize(
    "text, value",
    [("image_width=600", 600), ("flow=compare-area", "compare-area"), ("scale=null", None), ("seed=3", 3)],
)
def test_parse_params(text, value):
    assert parse_params([text]) == {text.split("=")[0]: value}


@pytest.mark.parametrize("bad", ["novalue", "=3", "two words=1"])
def test_parse_params_rejects_malformed(bad):
    with pytest.raises(UsageError):
        parse_params([bad])


def test_parser_options():
    a = _parser().parse_args(
        [
            "report",
            "a.ply",
            "b.ply",
            "--plant-height",
            "1.2",
            "--set",
            "area.som.rows=12",
            "--out",
            "r",
            "--flow",
            "compare-area",
        ]
    )
    assert a.inputs == ["a.ply", "b.ply"] and a.plant_height == 1.2 and a.overrides == ["area.som.rows=12"]
    with pytest.raises(SystemExit):
        _parser().parse_args(["report", "a.ply", "--plant-height", "1", "--scale", "2"])


def test_kernel_runs_this_python():
    from jupyter_client.kernelspec import KernelSpecManager

    spec = KernelSpecManager().get_kernel_spec(ensure_kernel())
    argv0 = spec.argv[0]
    assert argv0 in ("python", "python3") or Path(argv0).resolve() == Path(sys.executable).resolve()


def _tiny_notebook(path: Path, body: str) -> Path:
    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell("value = 1")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell("# a comment\n" + body)]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)
    return path


def test_failing_cell_is_one_line_and_keeps_the_previous_output(tmp_path):
    nb = _tiny_notebook(tmp_path / "nb.ipynb", "assert value < 2, 'value too big'\nprint(value)")
    out = tmp_path / "report.ipynb"
    execute_notebook(nb, out, {"value": 1}, label="good.ply")
    before = out.read_bytes()
    with pytest.raises(LaiflowError) as exc:
        execute_notebook(nb, out, {"value": 5}, label="bad.ply")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "bad.ply" in msg and "cell" in msg and "AssertionError" in msg and "value too big" in msg
    assert "assert value < 2" in msg  # the cell, by its first line of code
    assert out.read_bytes() == before  # the previous report is untouched
    failed = tmp_path / "report.failed.ipynb"
    assert failed.is_file() and "value too big" in failed.read_text()
    assert not list(tmp_path.glob(".*partial*"))


def test_index_links_reports_and_shows_failures(tmp_path):
    ok = ReportEntry(
        "in/a.ply",
        "a",
        tmp_path / "a",
        html=tmp_path / "a" / "report.html",
        numbers={
            "leaf_area_m2": 0.12345,
            "lai": 2.5,
            "n_plants": 2,
            "n_leaves": 11,
            "warnings": ["ground.ransac_plane: <tilted> soil"],
        },
    )
    bad = ReportEntry("in/b.ply", "b", tmp_path / "b", error="report b.ply: cell 3 failed with InputError: empty")
    text = index_html([ok, bad], base=tmp_path)
    assert 'href="a/report.html"' in text and "b/report.html" not in text
    assert "0.1235" in text and "2.500" in text and "&lt;tilted&gt;" in text
    assert "failed: report b.ply" in text and "1 of 2 inputs" in text


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from laiflow.synth import make_scene, write_scene

    d = tmp_path_factory.mktemp("scenes")
    paths = []
    for layout, seed in (("exp1", 11), ("exp2", 12)):
        # one SfM scale for both (the random pose otherwise): `laiflow report --scale` gives one for all inputs
        scene = make_scene(layout=layout, seed=seed, density=0.15, scale_range=(2.0, 2.0))
        paths.append(write_scene(scene, d / f"{layout}.ply")[0])
    return paths


@pytest.mark.slow
def test_report_two_scenes_gives_two_pages_and_an_index(scenes, tmp_path, capfd, caplog):
    from laiflow.synth import load_truth

    # Scale from the file's known unit (as a user of an SfM cloud with a ruler would give it).
    scale = [1.0 / load_truth(p)[0]["scale_units_per_m"] for p in scenes]
    out = tmp_path / "rep"
    a = _parser().parse_args(
        [
            "report",
            str(scenes[0]),
            str(scenes[1]),
            "--scale",
            str(scale[0]),
            "--out",
            str(out),
            "--param",
            "image_width=400",
            "--param",
            "image_height=300",
        ]
    )
    assert cmd_report(a) == 0
    printed, said = capfd.readouterr()  # the kernel's own stderr too (a subprocess)
    assert "index:" in printed and printed.count("leaf area") == 2
    # the kernel over private Unix sockets (no warning of unencrypted TCP), every image described
    assert "without encryption" not in said and "Alternative text is missing" not in caplog.text + said
    assert "No handler found for comm target" not in caplog.text + said  # open3d's Dash, no front-end here
    index = (out / "index.html").read_text()
    links = re.findall(r'href="([^"]+)"', index)
    assert sorted(links) == ["exp1/report.html", "exp2/report.html"]
    tops = []
    for name in ("exp1", "exp2"):
        folder = out / name
        for f in ("report.html", "report.ipynb", "result.json", "leaves.csv", "plants.csv", "segmented.ply"):
            assert (folder / f).is_file(), f
        page = (folder / "report.html").read_text()
        assert page.count("data:image/png;base64,") >= 6  # class, leaves, skeleton, lattice, grid, bars
        alts = re.findall(r'<img [^>]*alt="([^"]*)"', page)
        assert len(alts) == page.count("<img ") and "The cloud coloured by point class" in " ".join(alts)
        assert not re.search(r"<script[^>]*src=\"https?:", page)  # self-contained
        assert "laiflow.run(" not in page  # code cells hidden
        assert "against the scene" in page  # truth beside the synthetic input
        data = json.loads((folder / "result.json").read_text())
        # the plot from above (its heading and its image's alt text) for more than one plant, not for one
        top = "The plot from above: its plant points coloured by plant" in " ".join(alts)
        assert top == bool(re.search(r"<h2[^>]*>The plot from above", page)) == (data["n_plants"] > 1), name
        tops.append(top)
        assert f"{data['leaf_area_m2']:.4f}" in index
        nb = nbformat.read(folder / "report.ipynb", 4)
        assert not any(o.output_type == "error" for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert tops == [False, True]  # exp1 has one plant, exp2 two (one in each row)


def test_html_report_gives_each_described_image_its_alt_text():
    from laiflow.report.display import describe
    from laiflow.report.report import notebook_html
    from laiflow.viz import cloud_by_class, lattice_figure

    assert describe(cloud_by_class).startswith("The cloud coloured by point class")
    assert "``" not in describe(lattice_figure) and "Leaf.lattice_m" in describe(lattice_figure)
    png = {"image/png": "iVBORw0KGgo=\n", "text/plain": "<Image>"}
    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_code_cell(
                outputs=[
                    nbformat.v4.new_output(
                        "display_data", data=dict(png), metadata={"image/png": {"alt": 'leaves "by id" & <stem>'}}
                    ),
                    nbformat.v4.new_output("display_data", data=dict(png)),
                ]
            )
        ]
    )
    from html.parser import HTMLParser

    class Images(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.found: list[dict[str, str | None]] = []

        def handle_starttag(self, tag, attrs):  # type: ignore[no-untyped-def]
            if tag == "img":
                self.found.append(dict(attrs))

    parser = Images()
    parser.feed(notebook_html(nb))
    assert [i["src"].strip() for i in parser.found] == ["data:image/png;base64,iVBORw0KGgo="] * 2
    assert parser.found[0]["alt"] == 'leaves "by id" & <stem>'
    assert parser.found[1]["alt"] == "No description has been provided for this image"  # undescribed: nbconvert's
    assert "text/html" not in nb.cells[0].outputs[0].data  # the notebook itself is not changed
