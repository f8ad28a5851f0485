"""Faults during a run: unwritable or full output, Ctrl-C, plugins that raise or return garbage.

Guarantees checked: a failed run never leaves a result.json that looks finished, never
overwrites (or mixes with) a previous good result, and exits 2 (bad input/usage),
1 (internal error) or 130 (interrupted) with one line on stderr.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import laiflow
import laiflow.result as result_mod
from laiflow import registry
from laiflow.cli import main
from laiflow.errors import InputError, StageError, StageFailure
from laiflow.io import write as write_cloud
from laiflow.synth import make_scene
from laiflow.testing.files import make_dist

OUTPUTS = ("result.json", "leaves.csv", "plants.csv", "segmented.ply")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A one-plant scene file, its truth height and one finished result of it."""
    d = tmp_path_factory.mktemp("faults")
    s = make_scene(layout="row", n_plants=1, seed=5, density=0.1, transform=False)
    path = d / "plant.ply"
    write_cloud(s.cloud, path, labels=False)
    h = float(s.truth["tallest_plant_height_m"])
    return path, h, laiflow.run(path, plant_height=h, progress=False)


def previous_result(folder: Path) -> dict[str, bytes]:
    """A previous good result in ``folder`` (marked so an overwrite is visible), as bytes per file."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in OUTPUTS:
        (folder / name).write_bytes(f"previous {name}\n".encode())
    return {name: (folder / name).read_bytes() for name in OUTPUTS}


def unchanged(folder: Path, before: dict[str, bytes]) -> bool:
    now = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    return now == before and not list(folder.glob(".laiflow-tmp-*"))


def cli(*args: str) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(list(args))
    return rc, err.getvalue()


# ---------------------------------------------------------------- unwritable / full output


def test_output_below_a_regular_file_is_exit_2(scene, tmp_path):
    """As root chmod does not stop writes; a folder path below a regular FILE can never be created."""
    path, h, _ = scene
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    rc, err = cli("run", str(path), "--plant-height", str(h), "--out", str(blocker / "sub"))
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith(f"laiflow: error: cannot write to {blocker / 'sub'}") and "choose another --out" in err
    assert blocker.read_text() == "x"


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_output_in_proc_is_exit_2(scene):
    path, h, _ = scene
    rc, err = cli("run", str(path), "--plant-height", str(h), "--out", "/proc/laiflow-out")
    assert rc == 2 and err.count("\n") == 1 and "cannot write to /proc/laiflow-out" in err


def _enospc(*_a, **_k):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("fail_at", ["segmented.ply write", "leaves.csv move", "plants.csv move", "result.json move"])
def test_full_disk_never_touches_the_previous_result(scene, tmp_path, monkeypatch, fail_at):
    _, _, res = scene
    out = tmp_path / "out"
    before = previous_result(out)
    what, step = fail_at.split()
    if step == "write":
        monkeypatch.setattr("laiflow.io.write_segmented_ply", _enospc)
    else:
        real = os.replace

        def replace(src, dst):
            if Path(dst).parent == out and Path(src).name == what and ".previous" not in str(src):
                _enospc()
            return real(src, dst)

        monkeypatch.setattr(result_mod.os, "replace", replace)
    with pytest.raises(
        InputError, match=f"cannot write the results to {out}: No space left on device; nothing was overwritten"
    ):
        res.write(out)
    assert unchanged(out, before)


def test_successful_write_replaces_all_four_and_leaves_no_temp(scene, tmp_path):
    _, _, res = scene
    out = tmp_path / "out"
    previous_result(out)
    res.write(out)
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)
    assert json.loads((out / "result.json").read_text())["schema"] == "laiflow.result/1"
    assert (out / "leaves.csv").read_text().startswith("id,plant_id,area_m2")


# Ctrl-C: tests/test_ctrl_c.py


# ---------------------------------------------------------------- misbehaving plugins

PLUGIN = """
import numpy as np
from laiflow.errors import InputError
from laiflow.stages.base import Stage, StageParams


class _Base(Stage):
    version = "0.1"
    summary = "a misbehaving test stage"
    requires = ("cloud",)

    class Params(StageParams):
        pass


class Boom(_Base):
    name = "traits.fault_boom"

    def run(self, data, ctx):
        raise ZeroDivisionError("division by zero in the plugin")


class Garbage(_Base):
    name = "traits.fault_garbage"

    def run(self, data, ctx):
        return 42


class DropRows(_Base):
    name = "traits.fault_drop_rows"

    def run(self, data, ctx):
        data.cloud.cls = data.cloud.cls[:-1]
        return data


class Refuse(_Base):
    name = "traits.fault_refuse"

    def run(self, data, ctx):
        raise InputError("this cloud has no colours; pass an RGB cloud")


class Warn(_Base):
    name = "traits.fault_warn"

    def run(self, data, ctx):
        ctx.warn("a plugin warning", code="plugin_said")
        return data
"""
STAGES = {
    "traits.fault_boom": "Boom",
    "traits.fault_garbage": "Garbage",
    "traits.fault_drop_rows": "DropRows",
    "traits.fault_refuse": "Refuse",
    "traits.fault_warn": "Warn",
}


@pytest.fixture
def plugin_site(tmp_path, monkeypatch):
    site = make_dist(
        tmp_path / "site", "laiflow-faulty", "fake_faulty", PLUGIN, {k: f"fake_faulty:{v}" for k, v in STAGES.items()}
    )
    monkeypatch.syspath_prepend(str(site))
    registry.refresh()
    yield site
    sys.modules.pop("fake_faulty", None)
    registry.refresh()


def flow_with(stage: str) -> dict:
    return {"laiflow": 1, "name": "faulty", "stages": [{"type": "ground.ransac_plane"}, {"type": stage}]}


PLUGIN_FAULTS = [
    (
        "traits.fault_boom",
        StageFailure,
        1,
        "stage traits.fault_boom from laiflow-faulty failed: ZeroDivisionError: division by zero",
    ),
    (
        "traits.fault_garbage",
        StageFailure,
        1,
        "stage traits.fault_garbage from laiflow-faulty returned int, not FlowData; the result is not written",
    ),
    (
        "traits.fault_drop_rows",
        StageFailure,
        1,
        "stage traits.fault_drop_rows from laiflow-faulty broke the per-point label 'cls'",
    ),
    ("traits.fault_refuse", StageError, 2, "traits.fault_refuse (from laiflow-faulty): this cloud has no colours"),
]


@pytest.mark.parametrize("stage, error, code, message", PLUGIN_FAULTS, ids=[c[0] for c in PLUGIN_FAULTS])
def test_misbehaving_plugin_is_named_with_its_distribution(scene, plugin_site, tmp_path, stage, error, code, message):
    path, h, _ = scene
    with pytest.raises(error) as exc:
        laiflow.run(path, flow_with(stage), plant_height=h, progress=False)
    assert message in str(exc.value) and "\n" not in str(exc.value)
    assert exc.value.exit_code == code
    out = tmp_path / "out"
    before = previous_result(out)
    flow = tmp_path / "faulty.yaml"
    flow.write_text(json.dumps(flow_with(stage)))  # JSON is YAML
    rc, err = cli("run", str(path), "--flow", str(flow), "--out", str(out))
    assert rc == code and err.count("\n") == 1 and message in err, err
    assert unchanged(out, before)


def test_plugin_crash_in_a_real_process_is_exit_1_one_line(scene, plugin_site, tmp_path):
    path, _, _ = scene
    flow = tmp_path / "boom.yaml"
    flow.write_text(json.dumps(flow_with("traits.fault_boom")))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_site), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        [sys.executable, "-m", "laiflow", "run", str(path), "--flow", str(flow), "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(
        "laiflow: internal error: stage traits.fault_boom from laiflow-faulty"
    )
    assert not (out / "result.json").exists()


def test_every_warning_lands_in_result_json(scene, plugin_site, tmp_path):
    path, _, _ = scene
    bad = np.vstack([laiflow.read(path).points, [[np.nan, 0.0, 0.0]]])
    res = laiflow.run(bad, flow_with("traits.fault_warn"), progress=False)
    res.write(tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "result.json").read_text())["warnings"]
    assert {"stage": "traits.fault_warn", "code": "plugin_said", "message": "a plugin warning"} in saved
    assert any(w["code"] == "points_dropped" and w["stage"] == "read" for w in saved)
    assert saved == res.warnings
