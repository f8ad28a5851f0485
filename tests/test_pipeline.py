"""End to end: a small synthetic scene through the paper flow, via the CLI and the API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import laiflow
from laiflow.cloud import PointClass
from laiflow.evaluate import compare_with_truth
from laiflow.io import read
from laiflow.synth import load_truth, make_scene, write_scene


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "laiflow", *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    s = make_scene(layout="exp2", seed=11, density=0.6)
    path = d / "scene.ply"
    write_scene(s, path)
    return path, s.truth


@pytest.fixture(scope="module")
def cli_run(scene, tmp_path_factory):
    path, truth = scene
    out = tmp_path_factory.mktemp("out")
    proc = cli("run", str(path), "--plant-height", str(truth["tallest_plant_height_m"]), "--out", str(out))
    return proc, out


def test_cli_run_writes_all_outputs(cli_run, scene):
    proc, out = cli_run
    assert proc.returncode == 0, proc.stderr
    assert "paper's A_GL / A_PGL" in proc.stdout and "LAI per ground area" in proc.stdout
    for name in ("result.json", "leaves.csv", "plants.csv", "segmented.ply"):
        assert (out / name).is_file()
    assert not list(out.glob(".laiflow-tmp-*"))
    res = json.loads((out / "result.json").read_text())
    assert res["schema"] == "laiflow.result/1"
    assert res["n_plants"] == len(scene[1]["plants"])
    assert res["leaf_area_m2"] > 0 and res["lai"] >= 1.0
    assert res["provenance"]["flow"]["name"] == "laiflow"  # the default flow
    assert len(res["input"]["sha256"]) == 64
    leaves_csv = (out / "leaves.csv").read_text().splitlines()
    assert leaves_csv[0].startswith("id,plant_id,area_m2") and len(leaves_csv) == res["n_leaves"] + 1


def test_segmented_ply_lines_up_with_the_input(cli_run, scene):
    _, out = cli_run
    seg = read(out / "segmented.ply")
    src = read(scene[0])
    assert len(seg) == len(src)
    np.testing.assert_allclose(seg.input_points, src.input_points, rtol=0, atol=1e-9)
    cls = np.asarray(seg.fields["class"])
    leaf = np.asarray(seg.fields["leaf_id"])
    assert set(np.unique(cls)) <= {0, 1, 2, 3, 4}
    assert ((leaf >= 0) == (cls == 2)).all()


def test_api_matches_truth_reasonably(scene):
    path, truth = scene
    result = laiflow.run(path, plant_height=truth["tallest_plant_height_m"], progress=False)
    t, labels = load_truth(path)
    cmp = compare_with_truth(result, t, labels)
    # Loose bounds: the accuracy benchmark (docs/accuracy.md) holds the real targets.
    assert cmp["total_area_error"] < 0.15
    assert cmp["scale_error"] < 0.03
    assert cmp["leaf_recall"] > 0.6
    assert cmp["n_plants"] == cmp["n_plants_true"]
    # what flowed between the stages is typed (the viz and report code read it)
    from laiflow.flow.data import ClusterSkeleton, LeafFitCache
    from laiflow.geometry.plants import Stem
    from laiflow.geometry.skeleton import Skeleton

    fd = result.flow_data
    assert fd.stems and all(isinstance(s, Stem) for s in fd.stems)
    assert fd.skeletons and all(
        isinstance(cs, ClusterSkeleton) and isinstance(cs.skeleton, Skeleton) for cs in fd.skeletons.values()
    )
    assert all(isinstance(leaf.fit_cache, LeafFitCache) for leaf in fd.leaves.values())


def test_bad_input_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\n")
    proc = cli("run", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert proc.stderr.startswith("laiflow: error: ") and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "o" / "result.json").exists()
    proc = cli("run", str(tmp_path / "missing.ply"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_conflicting_options_exit_2(scene):
    proc = cli("run", str(scene[0]), "--scale", "0.5", "--plant-height", "0.8")
    assert proc.returncode == 2 and "not allowed with argument" in proc.stderr


def test_stages_and_flows_commands():
    proc = cli("stages", "--json")
    assert proc.returncode == 0
    names = {s["name"] for s in json.loads(proc.stdout)}
    assert {"ground.ransac_plane", "segment.skf", "area.som"} <= names
    proc = cli("stages", "show", "area.som")
    assert proc.returncode == 0 and "rows" in proc.stdout
    proc = cli("stages", "show", "area.somm")
    assert proc.returncode == 2 and "did you mean 'area.som'" in proc.stderr
    proc = cli("validate", "paper")
    assert proc.returncode == 0 and "is valid" in proc.stdout
    proc = cli("flows")
    assert proc.returncode == 0 and "paper" in proc.stdout


def test_invalid_flow_file_exit_2(tmp_path):
    f = tmp_path / "f.yaml"
    f.write_text(
        "laiflow: 1\nname: x\nstages:\n  - type: ground.ransac_plane\n    threshold_spacin: 2\n  - type: area.soom\n"
    )
    proc = cli("validate", str(f))
    assert proc.returncode == 2
    assert "threshold_spacin: unknown parameter; did you mean 'threshold_spacing'?" in proc.stderr
    assert "area.soom" in proc.stderr


def test_failed_run_keeps_previous_result(cli_run, tmp_path, scene):
    _, out = cli_run
    before = (out / "result.json").read_bytes()
    bad = tmp_path / "empty.ply"
    bad.write_text("")
    proc = cli("run", str(bad), "--out", str(out))
    assert proc.returncode == 2
    assert (out / "result.json").read_bytes() == before


def test_a_cloud_passed_in_is_not_relabelled(scene):
    # A notebook reads a cloud once and runs flows on it; each result keeps its own labels
    # and the caller's Cloud stays as it was read.
    path, truth = scene
    cloud = read(path)
    first = laiflow.run(cloud, plant_height=truth["tallest_plant_height_m"], progress=False)
    assert (cloud.cls == PointClass.UNASSIGNED).all() and (cloud.leaf_id == -1).all() and (cloud.plant_id == -1).all()
    labels = first.cloud.leaf_id.copy()
    assert (labels >= 0).any()
    second = laiflow.run(cloud, plant_height=1.5 * truth["tallest_plant_height_m"], progress=False)
    assert second.cloud is not first.cloud
    np.testing.assert_array_equal(first.cloud.leaf_id, labels)
    assert first.cloud.points is cloud.points  # the coordinates are shared, not copied
