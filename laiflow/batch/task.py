"""The work of one input, as a Dask task: skip it if done, else run the flow and write it.

Runs on a worker; everything it needs travels in a picklable :class:`Job` and it returns
an :class:`~laiflow.batch.summary.InputOutcome`, never raising for a bad input.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from laiflow.batch.summary import InputOutcome, outcome_numbers
from laiflow.errors import InputError, LaiflowError

__all__ = ["Job", "finished_result", "process_input", "resume_key"]

logger = logging.getLogger(__name__)

#: Folder of ``DIR`` holding, per output name, the key a result was made with.
STATE_DIR = ".laiflow-batch"


@dataclass(frozen=True)
class Job:
    """One input and everything a worker needs to process it (all paths absolute)."""

    input: str
    path: str
    out_dir: str
    state_file: str
    flow: Any
    flow_sha256: str
    overrides: tuple[str, ...] = ()
    plant_height: float | None = None
    scale: float | None = None
    options: dict[str, Any] = field(default_factory=dict)


def resume_key(job: Job, input_sha256: str, version: str) -> dict[str, Any]:
    """What must be equal for an earlier result to count as this job's result."""
    return {
        "input_sha256": input_sha256,
        "flow_sha256": job.flow_sha256,
        "overrides": list(job.overrides),
        "laiflow_version": version,
        "plant_height_m": job.plant_height,
        "scale_m_per_unit": job.scale,
        "options": dict(sorted(job.options.items())),
    }


def finished_result(job: Job, key: dict[str, Any]) -> dict[str, Any] | None:
    """The existing result.json content when it was made with ``key``, else None.

    result.json must exist and carry the input sha256, flow sha256, overrides and
    laiflow version of ``key`` (``input.sha256`` and ``provenance``); the run options
    (scale, planting geometry, seed) are checked in the batch's state file, which also
    holds the sha256 of that very result.json.
    """
    result_path = Path(job.out_dir) / "result.json"
    try:
        raw = result_path.read_bytes()
        result = json.loads(raw)
        state = json.loads(Path(job.state_file).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    prov = result.get("provenance") or {}
    flow = prov.get("flow") or {}
    same = (
        (result.get("input") or {}).get("sha256") == key["input_sha256"]
        and flow.get("sha256") == key["flow_sha256"]
        and list(flow.get("overrides") or []) == key["overrides"]
        and prov.get("laiflow_version") == key["laiflow_version"]
        and state.get("key") == key
        and state.get("result_sha256") == hashlib.sha256(raw).hexdigest()
    )
    return result if same else None


def process_input(job: Job) -> InputOutcome:
    """Process one input: skip it when its result is current, else run and write it.

    A :class:`~laiflow.errors.LaiflowError` (corrupt file, a stage that cannot work on
    this input) and any crash become a failed outcome with a one-line reason.
    """
    from laiflow._version import __version__
    from laiflow.api import file_sha256, run
    from laiflow.io.atomic import atomic_write_json

    t0 = time.perf_counter()
    outcome = InputOutcome(job.input, job.out_dir, numbers={"laiflow_version": __version__})
    try:
        try:
            sha = file_sha256(job.path)
        except OSError as exc:
            raise InputError(f"{job.input}: cannot read the file: {exc.strerror or exc}") from None
        key = resume_key(job, sha, __version__)
        done = finished_result(job, key)
        if done is not None:
            outcome.status, outcome.numbers = "skipped", outcome_numbers(done)
            return outcome
        result = run(
            job.path,
            job.flow,
            plant_height=job.plant_height,
            scale=job.scale,
            overrides=list(job.overrides),
            progress=False,
            **job.options,
        )
        result.write(job.out_dir)
        written = (Path(job.out_dir) / "result.json").read_bytes()
        Path(job.state_file).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(job.state_file, {"key": key, "result_sha256": hashlib.sha256(written).hexdigest()})
        outcome.status, outcome.numbers = "ok", outcome_numbers(result.data)
    except LaiflowError as exc:
        outcome.status, outcome.error, outcome.exit_code = "failed", type(exc).__name__, exc.exit_code
        outcome.reason = str(exc).splitlines()[0]
    except MemoryError:
        outcome.status, outcome.error, outcome.exit_code = "failed", "MemoryError", 1
        outcome.reason = "out of memory; give each worker more memory (fewer --workers) or add a voxel.downsample stage"
    except Exception as exc:
        logger.debug("input %s crashed", job.input, exc_info=True)
        outcome.status, outcome.error, outcome.exit_code = "failed", type(exc).__name__, 1
        outcome.reason = f"internal error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(
            ": "
        )
    finally:
        outcome.seconds = time.perf_counter() - t0
    return outcome
