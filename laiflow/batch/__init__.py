"""Field-scale batches: one flow over many point clouds on Dask (``laiflow batch``).

>>> from laiflow.batch import run_batch  # doctest: +SKIP
>>> summary = run_batch(["plots/"], flow="laiflow", out="out", heights_csv="heights.csv")
>>> summary.exit_code, summary.summary_csv

Names are imported on first use, so ``laiflow.batch.cli`` (imported by the ``laiflow``
command) does not import Dask until a batch runs.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "BatchInput",
    "BatchSummary",
    "InputOutcome",
    "expand_inputs",
    "local_cluster_size",
    "plan_inputs",
    "read_heights_csv",
    "run_batch",
]

_WHERE = {
    "BatchInput": "inputs",
    "expand_inputs": "inputs",
    "plan_inputs": "inputs",
    "read_heights_csv": "inputs",
    "local_cluster_size": "runner",
    "run_batch": "runner",
    "BatchSummary": "summary",
    "InputOutcome": "summary",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"laiflow.batch.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'laiflow.batch' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
