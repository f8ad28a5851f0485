"""The run context handed to every stage: options, seed, warnings, progress."""

from __future__ import annotations

import logging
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
    progress: bool | None = None  # None: on a terminal or in a notebook only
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

    def progress(self, items: Iterable[T], *, total: int | None = None, what: str = "") -> Iterator[T]:
        """Iterate ``items`` with a progress bar ``<stage id> <what>`` (count, rate, ETA; :mod:`laiflow.progress`).

        Drawn as ``options.progress`` says: True always, False never, None (the default)
        on a terminal or in a notebook only. ``total`` defaults to ``len(items)``.
        """
        from laiflow.progress import track

        label = f"{self.stage_id} {what}".strip()
        yield from track(items, total=total, desc=label, unit=what or "it", enabled=self.options.progress)

    def info(self, message: str, *args: Any) -> None:
        log.info("%s: " + message, self.stage_id, *args)
