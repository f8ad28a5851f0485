"""laiflow batch on a real dask.distributed cluster: failures recorded, resume, worker death."""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from laiflow.api import run  # noqa: E402
from laiflow.batch import local_cluster_size, run_batch  # noqa: E402
from laiflow.batch.cli import add_batch_parser, cmd_batch  # noqa: E402
from laiflow.cloud import Cloud  # noqa: E402
from laiflow.io import write  # noqa: E402

FLOW = """laiflow: 1
name: small
stages:
  - type: ground.ransac_plane
    iterations: {iterations}
  - type: denoise.statistical_outlier
  - type: scale.plant_height
  - type: cluster.euclidean
"""


def scene(seed: int, *, n_soil: int = 3000, per_plant: int = 600, n_plants: int = 3, units: float = 1.0) -> np.ndarray:
    """A noisy soil plane plus vertical strips (plants) of random height, in metres x ``1/units``."""
    rng = np.random.default_rng(seed)
    side = 0.4 * n_plants
    parts = [np.c_[rng.uniform(0, side, (n_soil, 2)), rng.normal(0, 0.002, n_soil)]]
    for i in range(n_plants):
        h = rng.uniform(0.5, 1.0)
        z = rng.uniform(0.03, h, per_plant)
        x = 0.2 + 0.4 * i + rng.uniform(-0.02, 0.02, per_plant)
        y = side / 2 + rng.uniform(-0.05, 0.05, per_plant) * z
        parts.append(np.c_[x, y, z])
    return np.concatenate(parts) / units


def put(path: Path, points: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    write(Cloud(points=points), path)
    return path


def _local_cluster(n_workers: int):
    """A real scheduler on 127.0.0.1 with ``n_workers`` single-threaded worker processes.

    A task that kills its worker fails at once (allowed-failures 0) and a worker holds
    only the task it runs (worker-saturation 1), as in laiflow's own local cluster.
    """
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0}):
        lc = distributed.LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=":0",
            memory_limit="2GiB",
        )
    client = distributed.Client(lc)
    return lc, client


@pytest.fixture(scope="module")
def cluster():
    """Two workers, shared by the tests of this module."""
    lc, client = _local_cluster(2)
    yield lc, client
    client.close()
    lc.close()


@pytest.fixture
def cluster3():
    """A worker per input of the worker-death test.

    Independent tasks are not queued on the scheduler (only root-ish ones are), so on two
    workers one of the small inputs could wait on the big input's worker and die with it
    (seen on a loaded machine).
    """
    lc, client = _local_cluster(3)
    yield lc, client
    client.close()
    lc.close()


@pytest.fixture(scope="module")
def plots(tmp_path_factory):
    root = tmp_path_factory.mktemp("plots")
    good = [put(root / "field" / f"plot{i}.ply", scene(i, n_plants=2 + i % 2)) for i in range(3)]
    (root / "field" / "corrupt.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    # Soil only: scale.plant_height cannot work on it (a StageError).
    rng = np.random.default_rng(9)
    put(root / "field" / "soil.ply", np.c_[rng.uniform(0, 1, (2000, 2)), rng.normal(0, 1e-3, 2000)])
    flow = root / "flow.yaml"
    flow.write_text(FLOW.format(iterations=60), encoding="utf-8")
    return root, good, flow


def batch_cli(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    add_batch_parser(sub)
    return cmd_batch(p.parse_args(["batch", *argv]))


def rows(path: Path) -> dict[str, dict[str, str]]:
    return {Path(r["input"]).name: r for r in csv.DictReader(path.open(encoding="utf-8"))}


def mtimes(out: Path) -> dict[str, int]:
    return {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/result.json")}


def test_batch_records_failures_and_resumes(cluster, plots, tmp_path, capsys):
    lc, _ = cluster
    root, good, flow = plots
    out = tmp_path / "out"
    argv = [str(root / "field"), "--flow", str(flow), "--out", str(out), "--scheduler", lc.scheduler_address]
    assert batch_cli(argv) == 2
    printed = capsys.readouterr()
    assert "5 inputs: 3 ok, 2 failed, 0 skipped" in printed.out
    assert f"cluster: scheduler {lc.scheduler_address}, 2 workers now" in printed.err
    assert "failed: " in printed.err and "dashboard: " in printed.err
    summary = rows(out / "summary.csv")
    assert {k: r["status"] for k, r in summary.items()} == {
        "plot0.ply": "ok",
        "plot1.ply": "ok",
        "plot2.ply": "ok",
        "corrupt.ply": "failed",
        "soil.ply": "failed",
    }
    assert all(r["flow"] == "small" and r["laiflow_version"] for r in summary.values())
    errors = rows(out / "errors.csv")
    assert set(errors) == {"corrupt.ply", "soil.ply"}
    assert errors["corrupt.ply"]["error"] == "InputError" and "corrupt.ply" in errors["corrupt.ply"]["reason"]
    assert errors["soil.ply"]["error"] == "StageError" and "scale.plant_height" in errors["soil.ply"]["reason"]
    # Each input's folder holds exactly what laiflow run writes, with the same numbers.
    assert sorted(p.name for p in (out / "plot1").iterdir()) == [
        "leaves.csv",
        "plants.csv",
        "result.json",
        "segmented.ply",
    ]
    direct = run(good[1], str(flow), progress=False).data
    batch = json.loads((out / "plot1" / "result.json").read_text())
    assert batch["point_classes"] == direct["point_classes"] and batch["input"]["sha256"] == direct["input"]["sha256"]
    assert int(summary["plot1.ply"]["n_warnings"]) == len(direct["warnings"])
    assert not (out / "corrupt").exists()

    # Rerun: nothing is redone for the finished inputs.
    before = mtimes(out)
    assert set(before) == {"plot0", "plot1", "plot2"}
    assert batch_cli(argv) == 2
    assert mtimes(out) == before
    assert [rows(out / "summary.csv")[f"plot{i}.ply"]["status"] for i in range(3)] == ["skipped"] * 3

    # A killed batch: one result missing -> only that one is redone.
    (out / "plot2" / "result.json").unlink()
    capsys.readouterr()
    summary = run_batch([root / "field"], flow=flow, out=out, scheduler=lc.scheduler_address, progress=True)
    bar = capsys.readouterr().err  # inputs finished of 5, elapsed<ETA, rate, and the counts
    assert re.search(r"batch: +\d+%\|.*\| 5/5 \[\d\d:\d\d<00:00, .*done 1, failed 2, skipped 2\]", bar), bar
    assert {Path(o.input).name: o.status for o in summary.outcomes if o.status != "failed"} == {
        "plot0.ply": "skipped",
        "plot1.ply": "skipped",
        "plot2.ply": "ok",
    }
    after = mtimes(out)
    assert after["plot0"] == before["plot0"] and after["plot1"] == before["plot1"] and after["plot2"] > before["plot2"]

    # Another plant height or --set changes the results: everything is redone.
    summary = run_batch(
        [good[0]],
        flow=flow,
        out=out,
        scheduler=lc.scheduler_address,
        plant_height=1.9,
        overrides=["cluster.euclidean.min_points=20"],
    )
    assert [o.status for o in summary.outcomes] == ["ok"] and summary.exit_code == 0
    data = json.loads((out / "plot0" / "result.json").read_text())
    assert "--plant-height 1.9 m" in data["scale_source"]
    assert data["provenance"]["flow"]["overrides"] == ["cluster.euclidean.min_points=20"]


def test_heights_csv_per_input_and_checked_first(cluster, plots, tmp_path):
    lc, _ = cluster
    _, good, flow = plots
    mm = put(tmp_path / "mm" / "plot0.ply", scene(4, units=0.001))  # millimetres, same stem as good[0]
    heights = tmp_path / "h.csv"
    heights.write_text(f"input,scale_m_per_unit\n{good[0]},1\n{mm}, 0.001\n", encoding="utf-8")
    out = tmp_path / "out"
    summary = run_batch([good[0], mm], flow=flow, out=out, heights_csv=heights, scheduler=lc.scheduler_address)
    assert [o.status for o in summary.outcomes] == ["ok", "ok"]
    names = sorted(p.parent.name for p in out.glob("*/result.json"))
    assert len(names) == 2 and all(n.startswith("plot0-") for n in names)
    scales = sorted(json.loads(p.read_text())["scale_m_per_unit"] for p in out.glob("*/result.json"))
    assert scales == [0.001, 1.0]
    # An input missing from the CSV is an error before anything runs (no summary written).
    from laiflow.errors import InputError

    with pytest.raises(InputError, match="no row for 1 input"):
        run_batch([good[1]], flow=flow, out=tmp_path / "other", heights_csv=heights, scheduler=lc.scheduler_address)
    assert not (tmp_path / "other").exists()


def _pid_of(client, key_prefix: str, timeout: float = 60.0) -> int:
    """Pid of the worker process executing the task whose key starts with ``key_prefix``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for addr, keys in client.processing().items():
            if any(str(k).startswith(key_prefix) for k in keys):
                return client.run(os.getpid, workers=[addr])[addr]
        time.sleep(0.02)
    raise AssertionError(f"no task {key_prefix}* ever ran")


def test_worker_death_is_recorded_and_resumed(cluster3, tmp_path):
    lc, client = cluster3
    slow_flow = tmp_path / "slow.yaml"
    slow_flow.write_text(FLOW.format(iterations=5000), encoding="utf-8")  # seconds on the big cloud
    doomed = put(tmp_path / "in" / "big.ply", scene(1, n_soil=30000, per_plant=3000))
    others = [put(tmp_path / "in" / f"small{i}.ply", scene(10 + i)) for i in range(2)]
    out = tmp_path / "out"
    box: dict = {}

    def batch() -> None:
        box["s"] = run_batch([doomed, *others], flow=slow_flow, out=out, scheduler=lc.scheduler_address)

    thread = threading.Thread(target=batch)
    thread.start()
    pid = _pid_of(client, "laiflow-big-")
    time.sleep(0.3)
    os.kill(pid, signal.SIGKILL)  # as the kernel's OOM killer or a job scheduler would
    thread.join(timeout=600)  # seconds idle; a bound for a hung batch, not a speed check
    assert not thread.is_alive(), "the batch did not finish within 10 minutes of its worker's death"
    summary = box["s"]
    status = {Path(o.input).name: o for o in summary.outcomes}
    assert status["big.ply"].status == "failed" and status["big.ply"].error == "KilledWorker"
    assert "worker died" in status["big.ply"].reason and status["big.ply"].exit_code == 1
    assert status["small0.ply"].status == status["small1.ply"].status == "ok"
    assert summary.exit_code == 1
    assert rows(out / "errors.csv")["big.ply"]["error"] == "KilledWorker"
    assert not (out / "big" / "result.json").exists()
    # The nanny restarts the worker; rerunning redoes only the killed input.
    client.wait_for_workers(3, timeout=60)
    again = run_batch([doomed, *others], flow=slow_flow, out=out, scheduler=lc.scheduler_address)
    assert [o.status for o in again.outcomes] == ["ok", "skipped", "skipped"] and again.exit_code == 0


def test_default_local_cluster(plots, tmp_path):
    _, good, flow = plots
    size = local_cluster_size()
    assert size["threads_per_worker"] == 1 and size["n_workers"] >= 1
    assert size["memory_limit"] * size["n_workers"] <= __import__("psutil").virtual_memory().total
    said: list[str] = []
    summary = run_batch([good[2]], flow=flow, out=tmp_path / "out", workers=1, announce=said.append)
    assert [o.status for o in summary.outcomes] == ["ok"] and summary.exit_code == 0
    assert any(m.startswith("cluster: local, 1 workers") for m in said)
    assert any(m.startswith("dashboard: ") for m in said)
    from laiflow.errors import UsageError

    with pytest.raises(UsageError, match="--workers"):
        run_batch([good[2]], flow=flow, out=tmp_path / "o2", workers=2, scheduler="tcp://127.0.0.1:1")
