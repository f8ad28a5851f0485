"""Ctrl-C in a real ``laiflow run`` process: exit 130, one line, the previous result untouched.

Each test runs a test-only stage (a fake installed distribution whose ``.dist-info``
advertises it in ``laiflow.stages``) that says on stderr when it has reached the place
to interrupt; SIGINT is sent only after that line, so nothing depends on timing.

The child always starts with Python's own SIGINT handler: a shell starts a background
job (``make test &``, or a non-interactive ``bash -c``) with SIGINT ignored and every
process below it inherits that, so Ctrl-C never reached the run and it exited 0 (the
failure of the old RANSAC-timed test on a busy machine, reproduced by starting pytest
that way).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from laiflow.io import write as write_cloud
from laiflow.synth import make_scene
from laiflow.testing.files import make_dist

OUTPUTS = ("result.json", "leaves.csv", "plants.csv", "segmented.ply")
INTERRUPTED = "laiflow: interrupted; no result was written"

PLUGIN = r'''
import ctypes
import sys
import threading
import time

import numba
import numpy as np
from scipy.spatial import cKDTree

from laiflow.stages.area import AreaStage
from laiflow.stages.base import Stage, StageParams, param


def say(text):
    sys.stderr.write(f"test-stage: {text}\n")
    sys.stderr.flush()


class _Base(Stage):
    version = "0.1"
    summary = "a stage for the Ctrl-C tests"
    requires = ("cloud",)

    class Params(StageParams):
        pass


class Block(_Base):
    """Wait (interruptibly) until Ctrl-C."""

    name = "traits.test_block"

    def run(self, data, ctx):
        say("blocking")
        threading.Event().wait(600)
        raise RuntimeError("no Ctrl-C came in 600 s")


class KdTree(_Base):
    """Threaded SciPy KD-tree queries until Ctrl-C; says how many of their worker threads still ran then."""

    name = "traits.test_kdtree"

    def run(self, data, ctx):
        pts = np.random.default_rng(0).random((100_000, 3))
        tree = cKDTree(pts)

        def announce():  # from another thread once the queries' worker threads run
            while not any("_thread_func" in t.name for t in threading.enumerate()):
                time.sleep(0.001)
            say("querying")

        threading.Thread(target=announce, daemon=True).start()
        try:
            for _ in range(100_000):
                tree.query(pts, k=8, workers=-1)
        except KeyboardInterrupt:
            alive = [t for t in threading.enumerate() if t.daemon and t.is_alive() and "_thread_func" in t.name]
            say(f"kd-tree workers running at the interrupt: {len(alive)}")
            raise
        raise RuntimeError("no Ctrl-C came")


_libc = ctypes.CDLL(None)
_access = _libc.access
_access.argtypes = [ctypes.c_ssize_t, ctypes.c_int]
_access.restype = ctypes.c_int
_write = _libc.write
_write.argtypes = [ctypes.c_int, ctypes.c_ssize_t, ctypes.c_size_t]
_write.restype = ctypes.c_ssize_t
_usleep = _libc.usleep
_usleep.argtypes = [ctypes.c_uint]
_usleep.restype = ctypes.c_int


@numba.njit(nogil=True)
def _hold(path, line):
    """Write `line` to stderr from inside the kernel, then return once the file `path` exists."""
    _write(2, line.ctypes.data, len(line))
    polls = 0
    while _access(path.ctypes.data, 0) != 0:
        _usleep(1000)
        polls += 1
    return polls


def _c_string(text):
    return np.frombuffer(text.encode() + b"\0", dtype=np.uint8)


class NumbaHold(_Base):
    """A compiled kernel that runs until the file `release` exists."""

    name = "traits.test_numba_hold"

    class Params(StageParams):
        release: str = param("", "the kernel returns once this file exists")

    def run(self, data, ctx):
        _hold(_c_string("/"), np.zeros(0, np.uint8))  # compiled before the line below is written
        line = np.frombuffer(b"test-stage: inside the kernel\n", dtype=np.uint8)
        try:
            _hold(_c_string(self.params.release), line)
        except KeyboardInterrupt:
            say("interrupted when the kernel returned")
            raise
        say("the kernel returned with no interrupt")
        threading.Event().wait(600)


class BlockLeaves(AreaStage):
    """An area estimator whose leaves never finish (on the leaf threads)."""

    name = "area.test_block_leaves"
    version = "0.1"
    summary = "leaves that take 10 minutes each"
    thread_safe = True

    def estimate(self, points, leaf, data, ctx):
        say(f"leaf {leaf.id} on {threading.current_thread().name}")
        time.sleep(600)
        return 0.0, None, {}
'''
STAGES = {
    "traits.test_block": "Block",
    "traits.test_kdtree": "KdTree",
    "traits.test_numba_hold": "NumbaHold",
    "area.test_block_leaves": "BlockLeaves",
}

#: Runs ``laiflow`` with Python's own SIGINT handler whatever the disposition it inherited.
LAUNCH = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from laiflow.cli import main; sys.argv[0] = 'laiflow'; raise SystemExit(main())"
)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A folder for PYTHONPATH: the test stages' module and their .dist-info."""
    entries = {k: f"fake_ctrl_c:{v}" for k, v in STAGES.items()}
    return make_dist(tmp_path_factory.mktemp("ctrl-c-site"), "laiflow-ctrl-c", "fake_ctrl_c", PLUGIN, entries)


@pytest.fixture(scope="module")
def cloud(tmp_path_factory) -> tuple[Path, float]:
    """Two plants (over 8 leaves, so that the area stage measures them on threads) and the tallest height."""
    d = tmp_path_factory.mktemp("ctrl-c-cloud")
    s = make_scene(layout="row", n_plants=2, seed=5, density=0.1, transform=False)
    assert len(s.truth["leaves"]) >= 8
    write_cloud(s.cloud, d / "plants.ply", labels=False)
    return d / "plants.ply", float(s.truth["tallest_plant_height_m"])


def flow_file(folder: Path, *stages: dict) -> Path:
    path = folder / "flow.yaml"
    path.write_text(json.dumps({"laiflow": 1, "name": "ctrl-c", "stages": list(stages)}))  # JSON is YAML
    return path


def previous_result(folder: Path) -> dict[str, bytes]:
    folder.mkdir(parents=True, exist_ok=True)
    for name in OUTPUTS:
        (folder / name).write_bytes(f"previous {name}\n".encode())
    return {name: (folder / name).read_bytes() for name in OUTPUTS}


def interrupt_run(site: Path, args: list[str], at: str, *, after_signal=None, sigint_ignored: bool = False):
    """Run ``laiflow ARGS``, send SIGINT once a stderr line contains ``at``; (exit code, stderr)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-c", LAUNCH, *args]
    if sigint_ignored:  # as a background job of a shell starts it
        cmd = ["bash", "-c", 'trap "" INT; exec "$@"', "bash", *cmd]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    seen = []
    try:
        for line in proc.stderr:
            seen.append(line)
            if at in line:
                proc.send_signal(signal.SIGINT)
                if after_signal is not None:
                    after_signal()
                break
        rest = proc.communicate(timeout=120)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = "".join(seen) + rest
    assert at in err, err
    return proc.returncode, err


def test_ctrl_c_mid_run_exits_130_and_keeps_the_previous_result(site, cloud, tmp_path):
    path, _ = cloud
    out = tmp_path / "out"
    before = previous_result(out)
    flow = flow_file(tmp_path, {"type": "ground.ransac_plane"}, {"type": "traits.test_block"})
    rc, err = interrupt_run(site, ["run", str(path), "--flow", str(flow), "--out", str(out)], "test-stage: blocking")
    assert rc == 130, err
    assert err.endswith(INTERRUPTED + "\n") and "Traceback" not in err, err
    now = {p.name: p.read_bytes() for p in out.iterdir()}
    assert now == before


def test_ctrl_c_reaches_the_run_when_the_tests_run_as_a_background_job(site, cloud, tmp_path):
    """The launcher undoes an inherited 'SIGINT ignored' (what made the old test exit 0)."""
    path, _ = cloud
    flow = flow_file(tmp_path, {"type": "traits.test_block"})
    args = ["run", str(path), "--flow", str(flow), "--out", str(tmp_path / "out")]
    rc, err = interrupt_run(site, args, "test-stage: blocking", sigint_ignored=True)
    assert rc == 130 and err.endswith(INTERRUPTED + "\n"), err


def test_ctrl_c_while_leaf_threads_are_busy_exits_at_once(site, cloud, tmp_path):
    """The leaves under way (10 minutes each) are not waited for; the leaves not started are dropped."""
    path, h = cloud
    stages = [{"type": t} for t in ("ground.ransac_plane", "denoise.statistical_outlier", "scale.plant_height")]
    stages += [{"type": t} for t in ("cluster.euclidean", "skeleton.level_set", "segment.skf", "plants.stems")]
    flow = flow_file(tmp_path, *stages, {"type": "area.test_block_leaves"})
    args = ["run", str(path), "--flow", str(flow), "--plant-height", str(h), "--out", str(tmp_path / "out")]
    rc, err = interrupt_run(site, args, "on laiflow-leaf")
    assert rc == 130 and err.endswith(INTERRUPTED + "\n") and "Traceback" not in err, err


def test_ctrl_c_during_threaded_kd_tree_queries_waits_for_their_workers(site, cloud, tmp_path):
    """SciPy's workers write into the query's arrays: the interrupt lands once they are done."""
    path, _ = cloud
    flow = flow_file(tmp_path, {"type": "traits.test_kdtree"})
    args = ["run", str(path), "--flow", str(flow), "--out", str(tmp_path / "out")]
    rc, err = interrupt_run(site, args, "test-stage: querying")
    assert "kd-tree workers running at the interrupt: 0" in err, err
    assert rc == 130 and err.endswith(INTERRUPTED + "\n") and "Fatal Python error" not in err, err


def test_ctrl_c_during_a_compiled_kernel_lands_when_it_returns(site, cloud, tmp_path):
    """A numba kernel holds the signal (no Python runs in it) but does not lose it."""
    path, _ = cloud
    release = tmp_path / "release"
    flow = flow_file(tmp_path, {"type": "traits.test_numba_hold", "release": str(release)})
    args = ["run", str(path), "--flow", str(flow), "--out", str(tmp_path / "out")]
    rc, err = interrupt_run(site, args, "test-stage: inside the kernel", after_signal=release.touch)
    assert "interrupted when the kernel returned" in err, err
    assert rc == 130 and err.endswith(INTERRUPTED + "\n"), err
