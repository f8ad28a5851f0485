"""The small exception hierarchy of laiflow.

Every error a user can cause derives from :class:`LaiflowError`. The CLI turns
these into a single ``laiflow: error: ...`` line and exit code 2; anything else
is an internal failure (exit code 1).
"""

from __future__ import annotations


class LaiflowError(Exception):
    """Base class of every error laiflow raises on purpose."""

    exit_code = 2


class InputError(LaiflowError):
    """A point-cloud file or array cannot be used (missing, corrupt, empty, ...)."""


class PointsError(InputError, ValueError):
    """An array of points is not (N, 3), has too few rows or non-finite coordinates.

    Also a :class:`ValueError`, what numpy-style callers of the geometry functions expect.
    """


class FlowError(LaiflowError):
    """A flow file is invalid. ``problems`` lists every problem found, with its place."""

    def __init__(self, message: str, problems: list[str] | None = None) -> None:
        self.problems = list(problems or [])
        if self.problems:
            message = message + "\n" + "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(message)


class PluginError(LaiflowError):
    """A stage cannot be loaded: missing, broken on import, or offered twice."""


class StageError(LaiflowError):
    """A stage could not do its job on this input (the message says why and what to try)."""

    def __init__(self, stage: str, message: str, distribution: str | None = None) -> None:
        self.stage = stage
        self.distribution = distribution
        where = stage if not distribution else f"{stage} (from {distribution})"
        super().__init__(f"{where}: {message}")


class UsageError(LaiflowError):
    """Options that contradict each other or are out of range."""


class StageFailure(LaiflowError):
    """A stage crashed (a bug in it, or a plugin returning garbage): an internal error."""

    exit_code = 1
