"""The batch's own outputs: ``summary.csv`` (one row per input) and ``errors.csv``.

Both are rewritten atomically whenever a result arrives, so a batch killed at any
moment leaves valid files; inputs not finished yet are ``pending`` in summary.csv.
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["ERROR_COLUMNS", "SUMMARY_COLUMNS", "BatchSummary", "InputOutcome", "outcome_numbers", "write_summary"]

logger = logging.getLogger(__name__)

SUMMARY_COLUMNS = [
    "input",
    "status",
    "leaf_area_m2",
    "projected_leaf_area_m2",
    "lai",
    "paper_lai_ratio",
    "lai_ground",
    "ground_area_m2",
    "ground_area_source",
    "n_plants",
    "n_rows",
    "n_leaves",
    "n_warnings",
    "seconds",
    "flow",
    "laiflow_version",
    "output",
]
ERROR_COLUMNS = ["input", "error", "reason", "output"]
#: Statuses of an input: finished ones, and ``pending`` while the batch runs.
STATUSES = ("ok", "failed", "skipped", "pending")


@dataclass
class InputOutcome:
    """What happened to one input.

    ``exit_code`` is 0 for ok/skipped, 2 for bad input (a :class:`~laiflow.errors.LaiflowError`
    such as a corrupt file or a stage that cannot work on it), 1 for an internal failure
    (a crash, or the worker died).
    """

    input: str
    output: str
    status: str = "pending"
    seconds: float | None = None
    numbers: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    reason: str = ""
    exit_code: int = 0

    def row(self, flow: str) -> dict[str, Any]:
        row = {
            "input": self.input,
            "status": self.status,
            "output": self.output,
            "seconds": None if self.seconds is None else round(self.seconds, 3),
            "flow": flow,
        }
        row.update(self.numbers)
        return row


def outcome_numbers(result: dict[str, Any]) -> dict[str, Any]:
    """The summary.csv numbers of a result.json mapping."""
    prov = result.get("provenance") or {}
    return {
        "leaf_area_m2": result.get("leaf_area_m2"),
        "projected_leaf_area_m2": result.get("projected_leaf_area_m2"),
        "lai": result.get("lai"),
        "paper_lai_ratio": result.get("paper_lai_ratio"),
        "lai_ground": result.get("lai_ground"),
        "ground_area_m2": result.get("ground_area_m2"),
        "ground_area_source": result.get("ground_area_source"),
        "n_plants": result.get("n_plants"),
        "n_rows": (result.get("rows") or {}).get("n_rows"),
        "n_leaves": result.get("n_leaves"),
        "n_warnings": len(result.get("warnings") or []),
        "flow": (prov.get("flow") or {}).get("name"),
        "laiflow_version": prov.get("laiflow_version"),
    }


def _csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: "" if r.get(c) is None else r.get(c) for c in columns})
    return buf.getvalue()


@dataclass
class BatchSummary:
    """The outcome of :func:`laiflow.batch.run_batch`: one :class:`InputOutcome` per input."""

    out: Path
    flow: str
    outcomes: list[InputOutcome]
    dashboard: str | None = None

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def n_ok(self) -> int:
        return self.count("ok")

    @property
    def n_failed(self) -> int:
        return self.count("failed")

    @property
    def n_skipped(self) -> int:
        return self.count("skipped")

    @property
    def failed(self) -> list[InputOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    @property
    def exit_code(self) -> int:
        """0 when every input is ok or skipped; 2 when any input was bad input; else 1."""
        codes = {o.exit_code for o in self.outcomes if o.status == "failed"}
        codes |= {1 for o in self.outcomes if o.status == "pending"}
        return 2 if 2 in codes else (1 if codes else 0)

    @property
    def summary_csv(self) -> Path:
        return self.out / "summary.csv"

    @property
    def errors_csv(self) -> Path:
        return self.out / "errors.csv"

    def rows(self) -> list[dict[str, Any]]:
        return [o.row(self.flow) for o in self.outcomes]

    def line(self) -> str:
        """One line: counts and where the summary is."""
        text = (
            f"{len(self.outcomes)} inputs: {self.n_ok} ok, {self.n_failed} failed, {self.n_skipped} skipped; "
            f"wrote {self.summary_csv}"
        )
        return text + (f" (reasons in {self.errors_csv})" if self.n_failed else "")


def write_summary(summary: BatchSummary) -> None:
    """Write summary.csv and errors.csv atomically (errors.csv always, header only when none failed)."""
    from laiflow.io.atomic import atomic_write_text

    atomic_write_text(summary.summary_csv, _csv(summary.rows(), SUMMARY_COLUMNS))
    errors = [{"input": o.input, "error": o.error, "reason": o.reason, "output": o.output} for o in summary.failed]
    atomic_write_text(summary.errors_csv, _csv(errors, ERROR_COLUMNS))
