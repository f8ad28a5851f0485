"""Run a flow over many inputs on Dask: a local cluster by default, any cluster by address.

One task per input (``client.submit(..., pure=False)``), results taken as they
complete (``as_completed``); summary.csv and errors.csv are rewritten after each.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import uuid
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from laiflow.batch.inputs import BatchInput, plan_inputs
from laiflow.batch.summary import BatchSummary, InputOutcome, write_summary
from laiflow.batch.task import STATE_DIR, Job, process_input
from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.thinning import available_cores
from laiflow.progress import progress_bar

__all__ = ["local_cluster_size", "run_batch", "worker_death_reason"]

logger = logging.getLogger(__name__)

#: Scheduler settings of the local cluster: a worker runs only the task it executes
#: (so a worker that dies takes no queued input with it) and a task that kills its
#: worker is retried once (a transient kill), then fails as KilledWorker.
LOCAL_CLUSTER_CONFIG = {
    "distributed.scheduler.worker-saturation": 1.0,
    "distributed.scheduler.allowed-failures": 1,
}


def local_cluster_size(workers: int | None = None) -> dict[str, Any]:
    """LocalCluster keywords sized to this machine: one single-threaded process per core.

    ``memory_limit`` is the machine's memory divided by the number of workers, in bytes.
    """
    import psutil

    n = available_cores() if workers is None else int(workers)
    if n < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    total = int(psutil.virtual_memory().total)
    return {"n_workers": n, "threads_per_worker": 1, "processes": True, "memory_limit": total // n}


def worker_death_reason(exc: BaseException, memory_limit: int | None = None) -> str:
    """One line for an input whose task erred outside laiflow (its worker died, ...)."""
    from distributed.scheduler import KilledWorker

    if isinstance(exc, KilledWorker):
        limit = f" (limit {memory_limit / 2**30:.1f} GiB per worker)" if memory_limit else ""
        return (
            "the worker died while processing it: killed, or out of memory"
            + limit
            + "; rerun with fewer --workers (more memory each) or add a voxel.downsample stage"
        )
    text = str(exc).splitlines()[0] if str(exc) else ""
    return (
        f"the task failed on the cluster: {type(exc).__name__}: {text}".rstrip(": ") + "; rerun the batch to retry it"
    )


class _StageLogLevel(WorkerPlugin):
    """Worker plugin: the level of the ``laiflow`` logger on the local workers.

    Stage warnings are in each result.json (and counted in summary.csv); printed by every
    worker process they would only break the progress bar.
    """

    name = "laiflow-log-level"

    def __init__(self, level: int) -> None:
        self.level = level

    def setup(self, worker: Any) -> None:
        logging.getLogger("laiflow").setLevel(self.level)


def _flow_for_workers(flow: Any) -> Any:
    """Built-in names and mappings as they are; a YAML path made absolute for remote workers."""
    from laiflow.flow.spec import builtin_flows

    if isinstance(flow, (str, os.PathLike)) and not (isinstance(flow, str) and flow in builtin_flows()):
        return str(Path(flow).resolve())
    return flow


@contextlib.contextmanager
def _dask_log_level() -> Iterator[None]:
    """Dask's own INFO chatter (workers starting, closing) hidden unless laiflow logs at DEBUG."""
    dask_log = logging.getLogger("distributed")
    before = dask_log.level
    if not logging.getLogger("laiflow").isEnabledFor(logging.DEBUG):
        dask_log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        dask_log.setLevel(before)


@contextlib.contextmanager
def _client(
    workers: int | None, scheduler: str | None, announce: Callable[[str], None]
) -> Iterator[tuple[Any, int | None]]:
    """A distributed Client on a new LocalCluster or on the scheduler at ``scheduler``."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise UsageError(
                "--workers sizes the local cluster; with --scheduler the cluster's own workers run the batch"
            )
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(
                f"cannot connect to the Dask scheduler at {scheduler}: {exc}; "
                "check the address and that 'dask scheduler' is running"
            ) from None
        announce(f"cluster: scheduler {scheduler}, {len(client.nthreads())} workers now")
        try:
            yield client, None
        finally:
            client.close()
        return
    size = local_cluster_size(workers)
    with dask.config.set(LOCAL_CLUSTER_CONFIG), warnings.catch_warnings():
        # Port 8787 taken: dask serves the dashboard on another port, which is announced below.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(dashboard_address=":8787", silence_logs=logging.ERROR, **size)
    try:
        client = Client(cluster)
        verbose = logging.getLogger("laiflow").isEnabledFor(logging.INFO)
        client.register_plugin(_StageLogLevel(logging.INFO if verbose else logging.ERROR))
        announce(f"cluster: local, {size['n_workers']} workers x 1 thread, {size['memory_limit'] / 2**30:.1f} GiB each")
        try:
            yield client, size["memory_limit"]
        finally:
            client.close()
    finally:
        cluster.close()


def _dashboard(client: Any) -> str | None:
    services = client.scheduler_info().get("services", {})
    if "dashboard" not in services:
        return None
    with contextlib.suppress(Exception):
        return str(client.dashboard_link)
    return None


def _jobs(
    planned: list[BatchInput], out: Path, flow: Any, flow_sha: str, overrides: list[str], options: dict[str, Any]
) -> list[Job]:
    return [
        Job(
            input=b.given,
            path=str(b.path),
            out_dir=str(out / b.name),
            state_file=str(out / STATE_DIR / f"{b.name}.json"),
            flow=flow,
            flow_sha256=flow_sha,
            overrides=tuple(overrides),
            plant_height=b.plant_height,
            scale=b.scale,
            options=dict(options),
        )
        for b in planned
    ]


def run_batch(
    inputs: Sequence[str | os.PathLike[str]],
    *,
    flow: Any = "laiflow",
    out: str | os.PathLike[str],
    workers: int | None = None,
    scheduler: str | None = None,
    plant_height: float | None = None,
    heights_csv: str | os.PathLike[str] | None = None,
    scale: float | None = None,
    overrides: list[str] | None = None,
    progress: bool | None = None,
    recursive: bool = False,
    seed: int = 0,
    up: str | None = None,
    row_spacing: float | None = None,
    plant_spacing: float | None = None,
    ground_area: float | None = None,
    announce: Callable[[str], None] | None = None,
) -> BatchSummary:
    """Run a flow on many point clouds on a Dask cluster; resumable.

    Parameters
    ----------
    inputs : sequence of str or path
        Files, folders (their point-cloud files; sub-folders with `recursive`) and globs.
    flow : str, path or dict
        Built-in flow name, YAML path or mapping, as for :func:`laiflow.run`.
    out : str or path
        Output folder: ``out/<input stem>/`` per input (as ``laiflow run`` writes it),
        ``out/summary.csv`` and ``out/errors.csv``.
    workers : int, optional
        Workers of the local cluster (default: one per core). Not with `scheduler`.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) to run on instead.
    plant_height, scale : float, optional
        Tallest plant's height in metres, or metres per input unit, for every input.
    heights_csv : str or path, optional
        CSV ``input,plant_height_m`` (or ``input,scale_m_per_unit``) per input.
    overrides : list of str, optional
        ``stage.param=value`` items (``--set``).
    progress : bool, optional
        Draw the progress bar (inputs finished, rate, ETA; done, failed, skipped); default:
        on a terminal or in a notebook only (:mod:`laiflow.progress`).
    seed, up, row_spacing, plant_spacing, ground_area
        As for :func:`laiflow.run`, for every input.
    announce : callable, optional
        Called with one-line messages (the cluster and its dashboard address).

    Returns
    -------
    BatchSummary
        One outcome per input (ok, failed or skipped); ``exit_code`` is 0 when all
        succeeded, 2 when any input was bad input, else 1.

    Raises
    ------
    LaiflowError
        Before anything runs: bad inputs, a bad heights CSV or an invalid flow.
    """
    from laiflow._version import __version__
    from laiflow.api import parse_up
    from laiflow.flow.spec import load_flow

    say = announce or (lambda msg: logger.info("%s", msg))
    for label, v in (("row spacing", row_spacing), ("plant spacing", plant_spacing), ("ground area", ground_area)):
        if v is not None and not v > 0:
            raise UsageError(f"{label} must be a positive number, got {v!r}")
    parse_up(up)  # a bad --up is a usage error before anything runs
    out_dir = Path(out).resolve()
    planned = plan_inputs(
        inputs, recursive=recursive, plant_height=plant_height, scale=scale, heights_csv=heights_csv, exclude=out_dir
    )
    overrides = list(overrides or [])
    flow_obj = load_flow(flow if not isinstance(flow, os.PathLike) else str(flow), overrides=overrides)
    try:
        (out_dir / STATE_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"cannot create the output folder {out_dir}: {exc.strerror or exc}; choose another --out"
        ) from None
    options = {
        "seed": seed,
        "up": up,
        "row_spacing": row_spacing,
        "plant_spacing": plant_spacing,
        "ground_area": ground_area,
    }
    options = {k: v for k, v in options.items() if v is not None}
    jobs = _jobs(planned, out_dir, _flow_for_workers(flow), flow_obj.sha256, overrides, options)
    summary = BatchSummary(out_dir, flow_obj.name, [InputOutcome(j.input, j.out_dir) for j in jobs])
    write_summary(summary)
    with (
        _dask_log_level(),
        _client(workers, scheduler, say) as (client, memory_limit),
        progress_bar(total=len(jobs), desc="batch", unit="input", enabled=progress) as bar,
    ):
        from distributed import as_completed

        summary.dashboard = _dashboard(client)
        hint = "" if importlib.util.find_spec("bokeh") else " (its pages need bokeh: pip install bokeh)"
        say(f"dashboard: {summary.dashboard or 'not available'}{hint}")
        tag = uuid.uuid4().hex[:8]
        futures = {
            client.submit(process_input, job, key=f"laiflow-{Path(job.out_dir).name}-{tag}", pure=False): i
            for i, job in enumerate(jobs)
        }
        try:
            for fut in as_completed(list(futures)):
                i = futures[fut]
                try:
                    outcome = fut.result()
                except Exception as exc:
                    outcome = InputOutcome(
                        jobs[i].input,
                        jobs[i].out_dir,
                        status="failed",
                        error=type(exc).__name__,
                        reason=worker_death_reason(exc, memory_limit),
                        exit_code=1,
                        numbers={"laiflow_version": __version__},
                    )
                summary.outcomes[i] = outcome
                write_summary(summary)
                bar.update()
                # drawn at every input (tqdm draws at most every 0.1 s, and skips steps when they come fast)
                bar.set_postfix_str(f"done {summary.n_ok}, failed {summary.n_failed}, skipped {summary.n_skipped}")
                if outcome.status == "failed":
                    logger.info("%s failed: %s", outcome.input, outcome.reason)
        finally:
            client.cancel([f for f in futures if not f.done()])
    return summary
