"""What the report notebook displays: figures that explain themselves when a product is missing."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from laiflow.errors import LaiflowError

__all__ = ["describe", "figure", "note"]

logger = logging.getLogger(__name__)


def note(text: str) -> Any:
    """A Markdown note for the report (an ``IPython.display.Markdown``)."""
    from IPython.display import Markdown

    return Markdown(f"> {text}")


def figure(fn: Callable[..., Any], result: Any, **kwargs: Any) -> Any:
    """``show(fn(result, **kwargs))``, or a note saying why the figure is missing.

    A flow without a skeleton or an occupancy grid still gets a report: the figure
    functions raise :class:`~laiflow.errors.LaiflowError` for a missing product and
    that message is shown in place of the image. The image's alternative text is the
    first line of ``fn``'s docstring (what the figure shows).
    """
    from laiflow.viz import show

    try:
        return show(fn(result, **kwargs), alt=describe(fn))
    except LaiflowError as exc:
        logger.info("%s", exc)
        return note(f"not shown: {exc}")


def describe(fn: Callable[..., Any]) -> str:
    """What a figure function draws: its docstring's first line, without reST markup."""
    import re

    first = next((ln.strip() for ln in (fn.__doc__ or "").splitlines() if ln.strip()), "")
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", first).replace("``", "")
    return text or getattr(fn, "__name__", "figure").replace("_", " ")
