"""Progress bars of long loops: tqdm's count, rate and ETA on a terminal, a widget in a notebook.

``enabled=None`` (the default everywhere: ``laiflow.run(progress=None)``, ``laiflow run``
without ``--quiet``, ``laiflow batch`` without ``--no-progress``) draws a bar only where
tqdm would: on stderr when it is a terminal, or as a widget in a Jupyter notebook
(:mod:`tqdm.auto`); never into a pipe, a file or a log. ``enabled=False`` never draws one,
``enabled=True`` always does. While a bar is drawn, log records on the console go through
:func:`tqdm.contrib.logging.logging_redirect_tqdm`, so that a warning is printed once, on
its own line, and the bar below it.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TextIO, TypeVar

T = TypeVar("T")

__all__ = ["progress_bar", "track"]


@contextlib.contextmanager
def progress_bar(
    *, total: int | None, desc: str = "", unit: str = "it", enabled: bool | None = None, file: TextIO | None = None
) -> Iterator[Any]:
    """A :class:`tqdm.auto.tqdm` bar for ``total`` steps, closed (and cleared) at the end of the block.

    Parameters
    ----------
    total : int or None
        Number of steps (None: a count and rate without a bar or ETA).
    desc : str
        Label left of the bar.
    unit : str
        What one step is, in the rate (``3.2leaves/s``).
    enabled : bool, optional
        True: draw; False: never; None: on a terminal or in a notebook only.
    file : text stream, optional
        Where to draw (default: ``sys.stderr`` when the bar starts).
    """
    from tqdm.auto import tqdm

    stream = sys.stderr if file is None else file
    bar = tqdm(
        total=total,
        desc=desc,
        unit=unit,
        disable=None if enabled is None else not enabled,
        leave=False,
        file=stream,
        **_unsized_terminal(stream),
    )
    try:
        if bar.disable:
            yield bar
        else:
            from tqdm.contrib.logging import logging_redirect_tqdm

            with logging_redirect_tqdm(tqdm_class=type(bar)):
                yield bar
    finally:
        bar.close()


def _unsized_terminal(stream: TextIO) -> dict[str, int]:
    """80 x 20 for a terminal that says it has no size (``docker run -t``), on which tqdm draws nothing."""
    try:
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, OSError, ValueError):  # not a terminal, or no file descriptor
        return {}
    return {} if size.columns and size.lines else {"ncols": 80, "nrows": 20}


def track(
    items: Iterable[T],
    *,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    enabled: bool | None = None,
    file: TextIO | None = None,
) -> Iterator[T]:
    """Iterate ``items``, one step of a :func:`progress_bar` per item (``total`` defaults to ``len(items)``)."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with progress_bar(total=total, desc=desc, unit=unit, enabled=enabled, file=file) as bar:
        for item in items:
            yield item
            bar.update()
