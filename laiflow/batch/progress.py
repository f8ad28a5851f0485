"""A one-line batch progress bar on a terminal (stderr), silent otherwise."""

from __future__ import annotations

import sys
from typing import TextIO

__all__ = ["BatchProgress"]


class BatchProgress:
    """Draw ``batch [####....] 7/20  done 5  failed 1  skipped 1  remaining 13``.

    Parameters
    ----------
    total : int
        Number of inputs.
    enabled : bool, optional
        Draw the bar; default: only when `stream` is a terminal.
    stream : text file, optional
        Where to draw (default ``sys.stderr``).
    width : int
        Characters of the bar itself.
    """

    def __init__(
        self, total: int, *, enabled: bool | None = None, stream: TextIO | None = None, width: int = 30
    ) -> None:
        self.total = int(total)
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(isatty and isatty()) if enabled is None else bool(enabled)
        self.width = int(width)
        self._last = 0

    def text(self, done: int, failed: int, skipped: int) -> str:
        """The bar for these counts (what :meth:`update` draws)."""
        finished = done + failed + skipped
        fill = int(self.width * finished / self.total) if self.total else self.width
        return (
            f"batch [{'#' * fill}{'.' * (self.width - fill)}] {finished}/{self.total}  "
            f"done {done}  failed {failed}  skipped {skipped}  remaining {self.total - finished}"
        )

    def update(self, done: int, failed: int, skipped: int) -> None:
        if not self.enabled:
            return
        line = self.text(done, failed, skipped)
        pad = " " * max(0, self._last - len(line))
        self._last = len(line)
        self.stream.write("\r" + line + pad)
        self.stream.flush()

    def close(self) -> None:
        """Clear the bar so the next output starts on a clean line."""
        if self.enabled and self._last:
            self.stream.write("\r" + " " * self._last + "\r")
            self.stream.flush()
            self._last = 0
