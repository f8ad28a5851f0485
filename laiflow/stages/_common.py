"""Small helpers shared by the built-in stages."""

from __future__ import annotations

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import StageError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData


def plant_mask(data: FlowData) -> np.ndarray:
    """Rows still candidates for plant material: not ground, not noise."""
    c = data.cloud.cls
    return (c != PointClass.GROUND) & (c != PointClass.NOISE)


def require_points(stage: str, n: int, need: int, what: str, hint: str) -> None:
    """Raise a one-line StageError when fewer than ``need`` points are left."""
    if n < need:
        raise StageError(stage, f"only {n} {what} left, at least {need} are needed; {hint}")


def id_rows(sorted_ids: np.ndarray, value: int) -> tuple[int, int]:
    """Rows ``[lo, hi)`` holding ``value`` in the ascending ``sorted_ids``.

    Searched in the array's own dtype: a list of Python ints would cast the
    whole array on every call (O(N) per leaf, so the per-leaf stages would grow
    with N x leaves on a field; docs/method.md, Leaf area).
    """
    lo, hi = np.searchsorted(sorted_ids, np.array([value, value + 1], dtype=sorted_ids.dtype))
    return int(lo), int(hi)


def warn_unmeasured(ctx: RunContext, failed: list[str], what: str) -> None:
    """One warning ``leaves_unmeasured`` for the leaves in ``failed`` (``"leaf 3 (5 points): why"``), if any.

    ``what`` says what became of them (``"count as 0 m2"``); the first five are named.
    """
    if failed:
        ctx.warn(
            f"{len(failed)} leaves {what}: " + "; ".join(failed[:5]) + (" ..." if len(failed) > 5 else ""),
            code="leaves_unmeasured",
        )
