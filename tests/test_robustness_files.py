"""Bad files, flows and options through the real command line (issue #8).

Every case goes through the CLI entry point (``laiflow.cli.main``; a few also as real
``python -m laiflow`` processes, to check the process exit code) and must end with exit code 2, exactly one stderr line
``laiflow: error: ...`` naming the culprit, and no result.json. Good-but-odd files
(a mesh PLY, a LAS with scale and UTM offset) must run and say what they did; bad meshes
are in tests/test_io_mesh.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import laiflow
from laiflow.cli import main
from laiflow.io import write as write_cloud
from laiflow.synth import make_scene

N = 60
_XYZ = np.random.default_rng(0).random((N, 3))
_HEAD = (
    "ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    "property {t} x\nproperty {t} y\nproperty {t} z\nend_header\n"
)
_BODY = _XYZ.astype("<f4").tobytes()
_PCD = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {d}\n"


def _head(n: int = N, t: str = "float") -> bytes:
    return _HEAD.format(n=n, t=t).encode()


#: name, file contents (None: no file; "dir": a directory), fragment of the one stderr line
BAD_FILES = [
    ("empty.ply", b"", "file is empty"),
    ("header_only.ply", _head(), "declares 60 vertices but the file holds only 0"),
    ("truncated.ply", _head() + _BODY[: len(_BODY) // 2 + 5], "declares 60 vertices but the file holds only 30"),
    ("count_too_high.ply", _head(N + 40) + _BODY, "declares 100 vertices but the file holds only 60"),
    ("count_too_low.ply", _head(N - 20) + _BODY, "fix the vertex count in the header"),
    ("unknown_type.ply", _head(t="quad") + _BODY, "unknown property type 'quad'"),
    (
        "stray_text.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n1 2 3\n4 5 six\n7 8 9\n",
        "line 9: PLY vertex row is not numbers",
    ),
    (
        "latin1_header.ply",
        b"ply\nformat ascii 1.0\ncomment caf\xe9\nelement vertex 1\nproperty float x\n"
        b"property float y\nproperty float z\nend_header\n1 2 3\n",
        "PLY header is not UTF-8",
    ),
    ("random_bytes.ply", np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8).tobytes(), "not a PLY file"),
    (
        "latin1_header.pcd",
        b"# \xff\xfe\n" + _PCD.format(n=1, d="ascii").encode() + b"1 2 3\n",
        "PCD header is not UTF-8",
    ),
    (
        "truncated.pcd",
        _PCD.format(n=N, d="binary").encode() + _BODY[:100],
        "declares 60 points but the file holds only 8",
    ),
    ("no_data_line.pcd", b"VERSION 0.7\nFIELDS x y z\n", "PCD header has no DATA line"),
    ("random_bytes.las", b"LASF" + bytes(300), "LAS"),
    ("only_nan.xyz", b"nan nan nan\ninf 1 2\n", "none has finite x, y, z"),
    ("scan.docx", b"PK\x03\x04", "extension '.docx' is not a point-cloud format"),
    ("a_directory.ply", "dir", "is a directory"),
    ("missing.ply", None, "no such file"),
]

GOOD_FLOW = "laiflow: 1\nname: t\nstages:\n  - type: ground.ransac_plane\n"
#: flow YAML text, fragment of the first stderr line, fragment of the listed problems
BAD_FLOWS = [
    ("invalid_yaml", "laiflow: 1\nstages: [\n  - type: x\n", "invalid YAML at line", None),
    ("tabs", "laiflow: 1\n\tname: t\n", "invalid YAML", None),
    ("not_a_mapping", "- ground.ransac_plane\n", "a flow is a YAML mapping", None),
    ("unknown_key", GOOD_FLOW + "stagse: []\n", "1 problem(s)", "stagse: unknown key"),
    ("wrong_type", GOOD_FLOW + "    iterations: many\n", "1 problem(s)", "iterations: Input should be a valid integer"),
    (
        "out_of_range",
        GOOD_FLOW + "    max_tilt_deg: 200\n",
        "1 problem(s)",
        "max_tilt_deg: Input should be less than or equal to 90",
    ),
    (
        "requires_mismatch",
        "laiflow: 1\nname: t\nstages:\n  - type: ground.ransac_plane\n  - type: segment.skf\n",
        "1 problem(s)",
        "segment.skf): needs",
    ),
    ("binary", "\xff\xfe\x00", "not a UTF-8 text file", None),
]


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """The real command in a subprocess (exit code of the process itself)."""
    return subprocess.run(
        [sys.executable, "-m", "laiflow", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def _main(args: list[str]) -> subprocess.CompletedProcess:
    """``laiflow.cli.main`` in-process: the same code path and streams, without interpreter start-up."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(args)
        except SystemExit as exc:  # argparse errors
            rc = exc.code
    return subprocess.CompletedProcess(args, rc, out.getvalue(), err.getvalue())


@pytest.fixture(scope="module")
def scene_ply(tmp_path_factory) -> tuple[Path, np.ndarray, float]:
    """A one-plant scene (15 k points) as a double PLY near the origin, its metric points and truth height."""
    d = tmp_path_factory.mktemp("scene")
    s = make_scene(layout="row", n_plants=1, seed=3, density=0.1, transform=False)
    path = d / "scene.ply"
    write_cloud(s.cloud, path, labels=False)
    return path, s.cloud.input_points, float(s.truth["tallest_plant_height_m"])


#: cases also run as real processes (the rest go through cli.main in-process)
IN_SUBPROCESS = ("truncated.ply", "missing.ply", "flow:invalid_yaml", "opt:scale_and_height", "opt:bad_up")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, scene_ply) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """Every bad case through the CLI entry point; a few also as real processes, in parallel."""
    root = tmp_path_factory.mktemp("bad")
    jobs: dict[str, tuple[list[str], Path]] = {}
    for name, content, _ in BAD_FILES:
        p = root / name
        if content == "dir":
            p.mkdir()
        elif content is not None:
            p.write_bytes(content)
        out = root / f"out-{name}"
        jobs[name] = (["run", str(p), "--out", str(out)], out)
    for name, text, _, _ in BAD_FLOWS:
        f = root / f"{name}.yaml"
        f.write_bytes(text.encode("latin-1") if name == "binary" else text.encode())
        out = root / f"out-flow-{name}"
        jobs[f"flow:{name}"] = (["run", str(scene_ply[0]), "--flow", str(f), "--out", str(out)], out)
        jobs[f"validate:{name}"] = (["validate", str(f)], out)
    for name, extra in OPTION_CASES:
        out = root / f"out-opt-{name}"
        jobs[f"opt:{name}"] = (["run", str(scene_ply[0]), *extra, "--out", str(out)], out)
    with ThreadPoolExecutor(len(IN_SUBPROCESS)) as pool:
        real = dict(zip(IN_SUBPROCESS, pool.map(lambda k: _cli(jobs[k][0], root), IN_SUBPROCESS)))
    cwd = os.getcwd()
    os.chdir(root)
    try:
        done = {k: real[k] if k in real else _main(a) for k, (a, _) in jobs.items()}
    finally:
        os.chdir(cwd)
    return {k: (done[k], jobs[k][1]) for k in jobs}


def _assert_one_line_exit_2(proc: subprocess.CompletedProcess, out: Path, fragment: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    first = proc.stderr.splitlines()[-1] if proc.stderr.startswith("usage:") else proc.stderr.splitlines()[0]
    assert first.startswith("laiflow: error: "), proc.stderr
    assert fragment in first, proc.stderr
    assert not (out / "result.json").exists()
    assert not list(out.glob(".laiflow-tmp-*")) if out.exists() else True
    return first


@pytest.mark.parametrize("name, content, fragment", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_file_is_one_line_exit_2(runs, name, content, fragment):
    proc, out = runs[name]
    _assert_one_line_exit_2(proc, out, fragment)
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert name in proc.stderr  # the line names the file
    assert proc.stdout == ""


@pytest.mark.parametrize("name, text, head, problem", BAD_FLOWS, ids=[c[0] for c in BAD_FLOWS])
@pytest.mark.parametrize("command", ["run", "validate"])
def test_bad_flow_is_exit_2_with_its_problems(runs, command, name, text, head, problem):
    proc, out = runs[f"{'flow' if command == 'run' else 'validate'}:{name}"]
    first = _assert_one_line_exit_2(proc, out, head)
    assert f"{name}.yaml" in first
    rest = proc.stderr.splitlines()[1:]
    if problem is None:
        assert rest == []
    else:  # FlowError: one line, then its problems as "  - ..." lines
        assert rest and all(r.startswith("  - ") for r in rest), proc.stderr
        assert any(problem in r for r in rest), proc.stderr


OPTION_CASES = [
    ("scale_and_height", ["--scale", "0.5", "--plant-height", "0.8"]),
    ("negative_height", ["--plant-height", "-1"]),
    ("nan_scale", ["--scale", "nan"]),
    ("bad_up", ["--up", "w"]),
    ("row_without_plant_spacing", ["--row-spacing", "0.76"]),
    ("set_without_equals", ["--set", "area.som.rows"]),
    ("set_unknown_stage", ["--set", "area.soom.rows=3"]),
    ("set_out_of_range", ["--set", "area.som.rows=0"]),
    ("unknown_format", ["--format", "dwg"]),
    ("mesh_points_and_spacing", ["--mesh-points", "10", "--mesh-spacing", "0.1"]),
    ("mesh_points_zero", ["--mesh-points", "0"]),
]
OPTION_FRAGMENTS = {
    "scale_and_height": "not allowed with argument",
    "negative_height": "expected a positive number, got '-1'",
    "nan_scale": "expected a positive number, got 'nan'",
    "bad_up": "--up 'w': expected one of x, y, z",
    "row_without_plant_spacing": "give both --row-spacing and --plant-spacing",
    "set_without_equals": "--set 'area.som.rows': expected stage.param=value",
    "set_unknown_stage": "1 problem(s)",
    "set_out_of_range": "1 problem(s)",
    "unknown_format": "unknown read format 'dwg'",
    "mesh_points_and_spacing": "not allowed with argument",
    "mesh_points_zero": "--mesh-points must be a whole number >= 1, got 0",
}


@pytest.mark.parametrize("name", [c[0] for c in OPTION_CASES])
def test_bad_option_is_exit_2(runs, name):
    proc, out = runs[f"opt:{name}"]
    _assert_one_line_exit_2(proc, out, OPTION_FRAGMENTS[name])


@pytest.mark.slow
def test_mesh_ply_is_sampled_and_says_how(tmp_path):
    """A PLY with faces is a mesh: its surface is sampled (here at --mesh-spacing 4 mm), not its vertices taken."""
    from laiflow.testing.files import plant_mesh

    mesh, truth = plant_mesh(seed=1)
    path = tmp_path / "plant.ply"
    mesh.export(path)
    out = tmp_path / "out"
    height = str(truth["tallest_plant_height_m"])
    proc = _cli(["run", str(path), "--plant-height", height, "--mesh-spacing", "0.004", "--out", str(out)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "result.json").read_text())
    m = res["input"]["mesh"]
    assert res["input"]["n_points"] == m["sampling"]["n_points"] == int(np.ceil(mesh.area / 0.004**2))
    assert (m["n_faces"], m["sampling"]["spacing"], m["sampling"]["spacing_source"]) == (
        len(mesh.faces),
        0.004,
        "mesh_spacing",
    )
    assert m["colours"] == "vertex" and not m["watertight"]
    assert not [w for w in res["warnings"] if w["stage"] == "read"]
    # measured -7.9 % (seed 1, 4 mm; -6.8 % before 2026-12-22): reported in docs/robustness.md, not tuned
    assert abs(res["leaf_area_m2"] / truth["total_leaf_area_m2"] - 1) < 0.10


def test_las_with_scale_and_utm_offset_gives_the_areas_of_the_origin_cloud(scene_ply, tmp_path):
    laspy = pytest.importorskip("laspy")
    path, pts, height = scene_ply
    utm = np.array([512_345.0, 5_012_345.0, 231.0])
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([1e-4, 1e-4, 1e-4])
    header.offsets = utm
    las = laspy.LasData(header)
    las.x, las.y, las.z = (pts + utm).T
    las.write(tmp_path / "plot.las")
    res = laiflow.run(tmp_path / "plot.las", plant_height=height, progress=False)
    ref = laiflow.run(path, plant_height=height, progress=False)
    assert res.data["input"]["offset"][0] > 5e5 and res.data["input"]["offset"][1] > 5e6
    assert not [w for w in res.warnings if w["code"] == "coordinate_precision"]  # 0.1 mm steps
    assert res.data["n_leaves"] == ref.data["n_leaves"]
    # LAS stores 0.1 mm integer steps (~1/40 of the spacing): areas move within noise only
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.02)


def test_signalling_nan_floats_are_dropped_without_a_python_warning(tmp_path):
    """Found by benchmarks/fuzz_readers.py: a flipped bit can make a float32 a signalling NaN,
    whose cast to float64 printed a RuntimeWarning on stderr beside the CLI's one line."""
    import warnings

    xyz = np.random.default_rng(2).random((50, 3)).astype("<f4")
    xyz.view("<u4")[7, 0] = 0x7F800001  # signalling NaN
    path = tmp_path / "snan.ply"
    path.write_bytes(_head(50) + xyz.tobytes())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cloud = laiflow.read(path)
    assert len(cloud) == 49 and cloud.meta["n_dropped_nonfinite"] == 1
