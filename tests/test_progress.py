"""Progress bars (tqdm): count, rate and ETA where asked for or on a terminal; nothing elsewhere.

Steps that must show a measured rate sleep longer than tqdm's refresh interval (0.1 s),
so the rate is drawn however slow the machine is.
"""

from __future__ import annotations

import fcntl
import io
import os
import pty
import re
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

import laiflow
from laiflow.io import write as write_cloud
from laiflow.progress import progress_bar, track
from laiflow.synth import make_scene
from laiflow.testing.files import make_dist

#: ``3/5 [00:00<00:00,  6.61leaves/s]`` (or ``1.52s/leaves``): done/total, elapsed<ETA, measured rate
RATE = r"(\d+)/(\d+) \[\d\d:\d\d<\d\d:\d\d, +\d+\.\d\d(?:{unit}/s|s/{unit})"
#: the first draw, before any rate is known: ``0/5 [00:00<?, ?leaves/s]``
START = r"0/\d+ \[00:00<\?, \?{unit}/s\]"
#: the stages that loop over clusters or leaves in the paper flow, and what they count
LOOPS = {
    "skeleton.level_set": "clusters",
    "segment.skf": "clusters",
    "area.leaf_surface": "leaves",
    "traits.leaf": "leaves",
}


def bar_text(stream: io.StringIO) -> str:
    return stream.getvalue()


def test_track_draws_count_rate_and_eta_when_enabled():
    out = io.StringIO()
    for _ in track(range(3), desc="area.som leaves", unit="leaves", enabled=True, file=out):
        time.sleep(0.15)
    text = bar_text(out)
    assert "area.som leaves:" in text and re.search(START.format(unit="leaves"), text), text
    assert re.search(RATE.format(unit="leaves"), text), text
    assert text.endswith("\r")  # cleared at the end (leave=False): the next output starts on a clean line


@pytest.mark.parametrize("enabled", [False, None])
def test_track_is_silent_when_disabled_or_not_on_a_terminal(enabled):
    out = io.StringIO()  # not a terminal
    assert list(track(range(3), desc="x", enabled=enabled, file=out)) == [0, 1, 2]
    assert out.getvalue() == ""


def test_bar_postfix_and_total_none():
    out = io.StringIO()
    with progress_bar(total=None, desc="batch", unit="input", enabled=True, file=out) as bar:
        time.sleep(0.15)
        bar.set_postfix_str("done 1, failed 0, skipped 0", refresh=False)
        bar.update()
    assert re.search(
        r"batch: 1input \[00:00, +\d+\.\d\d(input/s|s/input), done 1, failed 0, skipped 0\]", out.getvalue()
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> tuple[Path, float]:
    d = tmp_path_factory.mktemp("progress")
    s = make_scene(layout="row", n_plants=1, seed=5, density=0.1, transform=False)
    write_cloud(s.cloud, d / "plant.ply", labels=False)
    return d / "plant.ply", float(s.truth["tallest_plant_height_m"])


def test_run_with_progress_draws_every_loop_over_clusters_and_leaves(scene, capsys):
    path, h = scene
    result = laiflow.run(path, plant_height=h, progress=True)
    err = capsys.readouterr().err
    n = {"clusters": None, "leaves": len(result.leaves)}
    for stage, what in LOOPS.items():
        # the first draw of each (a rate and ETA once 0.1 s passed: how soon depends on the machine)
        first = re.search(rf"{re.escape(stage)} {what}: +0%\|[^|]*\| 0/(\d+) \[00:00<\?, \?{what}/s\]", err)
        assert first, (stage, err)
        assert n[what] is None or int(first.group(1)) == n[what]


@pytest.mark.parametrize("progress", [False, None])
def test_run_without_progress_or_terminal_draws_nothing(scene, capsys, progress):
    path, h = scene
    laiflow.run(path, plant_height=h, progress=progress)  # capsys' stderr is no terminal
    err = capsys.readouterr().err
    assert "it/s" not in err and "leaves/s" not in err and "clusters" not in err and "|" not in err, err


# ------------------------------------------------------------ a real terminal (pty)

PLUGIN = """
import time

from laiflow.stages.base import Stage, StageParams


class Warns(Stage):
    name = "traits.test_progress_warn"
    version = "0.1"
    summary = "loops with a progress bar and warns half way"
    requires = ("cloud",)

    class Params(StageParams):
        pass

    def run(self, data, ctx):
        for i in ctx.progress(range(4), what="items"):
            time.sleep(0.15)
            if i == 1:
                ctx.warn("half way through the items", code="test")
        return data
"""
WARNING = "laiflow: WARNING: traits.test_progress_warn: half way through the items"


@pytest.fixture(scope="module")
def warn_site(tmp_path_factory) -> Path:
    entries = {"traits.test_progress_warn": "fake_progress:Warns"}
    root = make_dist(
        tmp_path_factory.mktemp("progress-site"), "laiflow-progress-test", "fake_progress", PLUGIN, entries
    )
    (root / "flow.yaml").write_text(
        '{"laiflow": 1, "name": "warns", "stages": [{"type": "traits.test_progress_warn"}]}'
    )
    return root


def laiflow_on(site: Path, args: list[str], *, terminal: bool, size: tuple[int, int] = (24, 120)) -> str:
    """Run ``laiflow ARGS``, stderr on a pseudo-terminal of ``size`` (rows, columns) or a pipe; what it wrote."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "laiflow", *args]
    if not terminal:
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, check=True).stderr
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", *size, 0, 0))
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=slave, env=env)
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(master)
    assert proc.wait(timeout=300) == 0, b"".join(chunks).decode(errors="replace")
    return b"".join(chunks).decode(errors="replace")


@pytest.mark.parametrize("size", [(24, 120), (0, 0)], ids=["terminal", "terminal-without-size"])
def test_cli_draws_bars_on_a_terminal_and_prints_a_warning_once(scene, warn_site, tmp_path, size):
    path, _ = scene
    args = ["run", str(path), "--flow", str(warn_site / "flow.yaml"), "--out", str(tmp_path)]
    err = laiflow_on(warn_site, args, terminal=True, size=size)
    assert re.search(RATE.format(unit="items"), err), err
    assert err.count(WARNING) == 1, err
    line = next(ln for ln in err.replace("\r", "\n").splitlines() if WARNING in ln)
    assert line.strip() == WARNING  # on a line of its own, not glued to a bar


def test_cli_quiet_on_a_terminal_draws_nothing_but_the_warning(scene, warn_site, tmp_path):
    path, _ = scene
    args = ["run", str(path), "--flow", str(warn_site / "flow.yaml"), "--out", str(tmp_path), "--quiet"]
    err = laiflow_on(warn_site, args, terminal=True)
    assert err.replace("\r\n", "\n") == WARNING + "\n", err


def test_cli_into_a_pipe_draws_nothing_but_the_warning(scene, warn_site, tmp_path):
    path, _ = scene
    args = ["run", str(path), "--flow", str(warn_site / "flow.yaml"), "--out", str(tmp_path)]
    assert laiflow_on(warn_site, args, terminal=False) == WARNING + "\n"


def test_report_draws_a_bar_over_its_inputs(tmp_path, monkeypatch, capsys):
    import laiflow.report.report as report

    def fake_report(src, folder, **_):
        time.sleep(0.15)
        return report.ReportEntry(input=str(src), name=Path(folder).name, folder=Path(folder))

    monkeypatch.setattr(report, "report_one", fake_report)
    monkeypatch.setattr(report, "ensure_kernel", lambda *a, **k: "python3")
    entries, _ = report.make_reports(["a.ply", "b.ply"], tmp_path, progress=True)
    assert [e.name for e in entries] == ["a", "b"]
    err = capsys.readouterr().err
    assert "report:" in err and re.search(RATE.format(unit="input"), err), err
    report.make_reports(["a.ply"], tmp_path / "quiet", progress=False)
    assert "report:" not in capsys.readouterr().err
