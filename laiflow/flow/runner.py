"""Run a validated flow on a cloud, stage after stage, timing each."""

from __future__ import annotations

import logging
import time

import numpy as np

from laiflow.cloud import Cloud
from laiflow.errors import InputError, LaiflowError, StageError, StageFailure
from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData
from laiflow.flow.interrupt import interrupt_after_native_joins
from laiflow.flow.spec import Flow, FlowStage

log = logging.getLogger(__name__)

__all__ = ["run_flow"]


def _where(fs: FlowStage) -> str:
    dist = type(fs.stage).distribution
    name = fs.id if fs.id == fs.type else f"{fs.id} ({fs.type})"
    return f"stage {name}" + (f" from {dist}" if dist and dist != "laiflow" else "")


def _check_output(fs: FlowStage, out: object, n: int) -> FlowData:
    if not isinstance(out, FlowData):
        raise StageFailure(f"{_where(fs)} returned {type(out).__name__}, not FlowData; the result is not written")
    c = out.cloud
    for name in ("cls", "leaf_id", "plant_id"):
        arr = getattr(c, name)
        if not isinstance(arr, np.ndarray) or arr.shape != (n,):
            raise StageFailure(
                f"{_where(fs)} broke the per-point label '{name}' (rows must never be dropped; a stage that works "
                "on other rows declares changes_rows = True); the result is not written"
            )
    for leaf in out.leaves.values():
        if leaf.area_m2 is not None and not np.isfinite(leaf.area_m2):
            raise StageFailure(f"{_where(fs)} produced a non-finite area for leaf {leaf.id}; the result is not written")
    return out


#: Coordinates quantised coarser than these fractions of the point spacing are warned
#: about / refused (measured: areas move by <= 3 % up to 0.5 spacings, 15 % at 1 spacing;
#: see docs/robustness.md).
PRECISION_WARN_SPACINGS = 0.1
PRECISION_FAIL_SPACINGS = 0.5


def _check_precision(data: FlowData, ctx: RunContext) -> None:
    """Warn about (or refuse) coordinates stored too coarsely for the point spacing."""
    from laiflow.cloud import coordinate_step
    from laiflow.geometry._core.spacing import point_spacing

    step = coordinate_step(data.cloud)
    q = float(step.max())
    if not q > 0 or len(data.cloud) < 2:
        return
    try:
        spacing = point_spacing(data.cloud.points, rng=ctx.rng())
    except ValueError:
        return  # too few distinct points: the stages say so
    ratio = q / spacing
    dtype = data.cloud.meta.get("coord_dtype", "")
    what = f"LAS scale {q:.3g}" if data.cloud.meta.get("las_scale") is not None else f"{dtype} coordinates"
    mag = float(np.abs(data.cloud.input_points).max())
    where = (
        f"{what} (magnitude up to {mag:.4g} units) are quantised to {q:.3g} units, "
        f"{ratio:.2g} x the point spacing {spacing:.3g}"
    )
    fix = "store coordinates as double, or subtract a local origin before saving as float32"
    if ratio > PRECISION_FAIL_SPACINGS:
        raise InputError(f"{data.cloud.source or 'input'}: {where}; the shapes are lost at file level, so {fix}")
    if ratio > PRECISION_WARN_SPACINGS:
        ctx.warn(f"{where}; areas may be off by a few %; {fix}", code="coordinate_precision")


def run_flow(
    flow: Flow, cloud: Cloud, options: RunOptions | None = None
) -> tuple[FlowData, RunContext, dict[str, float]]:
    """Run every stage of ``flow`` on ``cloud``.

    Returns the final data, the context (with its warnings) and per-stage seconds.

    Raises
    ------
    StageError
        A stage could not do its job on this input (bad input: exit code 2).
    StageFailure
        A stage crashed or returned garbage (internal error: exit code 1).
    KeyboardInterrupt
        Ctrl-C, held while the main thread joins a native library's worker threads
        (:func:`~laiflow.flow.interrupt.interrupt_after_native_joins`).
    """
    with interrupt_after_native_joins():
        return _run_flow(flow, cloud, options)


def _run_flow(flow: Flow, cloud: Cloud, options: RunOptions | None) -> tuple[FlowData, RunContext, dict[str, float]]:
    ctx = RunContext(options=options or RunOptions())
    notes = [str(n) for n in cloud.meta.get("notes") or []]
    ctx.stage_id = "read"
    n_dropped = int(cloud.meta.get("n_dropped_nonfinite") or 0)
    for note in notes:
        if n_dropped and note.startswith(f"dropped {n_dropped} of "):
            continue  # the reader's note of the dropped rows: said once, below, with what to do
        ctx.warn(note, code="input")
    if n_dropped:
        ctx.warn(
            f"dropped {n_dropped} rows with NaN or Inf coordinates (not points); if that is more than the "
            "scanner's no-return rows, check the file's export",
            code="points_dropped",
        )
    data = FlowData(cloud=cloud)
    ctx.stage_id = "read"
    _check_precision(data, ctx)
    if ctx.options.up is not None:
        data.up = np.asarray(ctx.options.up, dtype=float)
    timings: dict[str, float] = {}
    n = len(cloud)
    changed_rows: FlowStage | None = None
    for fs in flow.stages:
        ctx.stage_id = fs.id
        log.info("running %s", _where(fs))
        t0 = time.perf_counter()
        try:
            out = fs.stage.run(data, ctx)
        except StageError:
            raise
        except LaiflowError as exc:
            raise StageError(fs.id, str(exc), type(fs.stage).distribution) from exc
        except (KeyboardInterrupt, MemoryError):
            raise
        except Exception as exc:
            log.debug("stage %s failed", fs.id, exc_info=True)
            raise StageFailure(f"{_where(fs)} failed: {type(exc).__name__}: {exc}") from exc
        out = out if out is not None else data
        if type(fs.stage).changes_rows and isinstance(out, FlowData) and len(out.cloud) != n:
            n = len(out.cloud)  # it works on other rows from here on; its finalizer maps them back
            changed_rows = fs
        data = _check_output(fs, out, n)
        data.provided.update(type(fs.stage).provides)
        timings[fs.id] = round(time.perf_counter() - t0, 4)
    for finish in reversed(data.finalizers):
        data = finish(data)
    if changed_rows is not None and len(data.cloud) != len(cloud):
        raise StageFailure(
            f"{_where(changed_rows)} changed the cloud's rows ({len(cloud)} -> {len(data.cloud)} after the "
            "finalizers) and registered no finalizer that restores them; the result is not written"
        )
    return data, ctx, timings
