"""The run context handed to every stage: options, seed, warnings, progress."""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")
log = logging.getLogger("laiflow")

__all__ = ["RunContext", "RunOptions"]


@dataclass(frozen=True)
class RunOptions:
    """Options of one run that are not stage parameters.

    Lengths are metres. ``up`` is a unit vector in input axes (``--up``).
    """

    plant_height_m: float | None = None
    scale_m_per_unit: float | None = None
    up: tuple[float, float, float] | None = None
    row_spacing_m: float | None = None
    plant_spacing_m: float | None = None
    ground_area_m2: float | None = None
    seed: int = 0
    progress: bool | None = None  # None: only on a terminal
    #: A soil plane ``(nx, ny, nz, d)`` in the cloud's (recentred) input frame that the ground
    #: stage takes instead of searching (then labelling soil and what lies below as for a plane
    #: it found): set by :func:`laiflow.run` for its second pass over a potted plant, the plane
    #: through the stem foot (see ``plants.stems``).
    soil_plane: tuple[float, float, float, float] | None = None


@dataclass
class RunContext:
    """What a stage gets besides the data: options, rng, warnings and progress."""

    options: RunOptions = field(default_factory=RunOptions)
    warnings: list[dict[str, str]] = field(default_factory=list)
    stage_id: str = ""

    def rng(self, salt: int = 0) -> np.random.Generator:
        """A generator seeded from the run seed, the stage id and ``salt``."""
        key = sum((i + 1) * ord(c) for i, c in enumerate(self.stage_id))
        return np.random.default_rng([self.options.seed, key, salt])

    def warn(self, message: str, *, code: str = "warning") -> None:
        """Record a warning; it lands in result.json under ``warnings``."""
        self.warnings.append({"stage": self.stage_id, "code": code, "message": message})
        log.warning("%s: %s", self.stage_id, message)

    @property
    def show_progress(self) -> bool:
        if self.options.progress is not None:
            return self.options.progress
        return sys.stderr.isatty()

    def progress(self, items: Iterable[T], *, total: int | None = None, what: str = "") -> Iterator[T]:
        """Iterate ``items``, drawing a one-line progress bar on a terminal only."""
        if not self.show_progress:
            yield from items
            return
        total = total if total is not None else (len(items) if hasattr(items, "__len__") else None)  # type: ignore[arg-type]
        label = f"{self.stage_id} {what}".strip()
        done = 0
        for item in items:
            yield item
            done += 1
            if total:
                width = 30
                fill = int(width * done / total)
                sys.stderr.write(f"\r  {label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
                sys.stderr.flush()
        if total:
            sys.stderr.write("\r" + " " * (len(label) + 50) + "\r")
            sys.stderr.flush()

    def info(self, message: str, *args: Any) -> None:
        log.info("%s: " + message, self.stage_id, *args)
