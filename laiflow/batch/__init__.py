"""Field-scale batches: one flow over many point clouds on Dask (``laiflow batch``).

>>> from laiflow.batch import run_batch  # doctest: +SKIP
>>> summary = run_batch(["plots/"], flow="paper", out="out", heights_csv="heights.csv")
>>> summary.exit_code, summary.summary_csv
"""

from __future__ import annotations

from laiflow.batch.inputs import BatchInput, expand_inputs, plan_inputs, read_heights_csv
from laiflow.batch.runner import local_cluster_size, run_batch
from laiflow.batch.summary import BatchSummary, InputOutcome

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
