"""Command-line options that several ``laiflow`` sub-commands share (``run``, ``batch``, ``report``).

Argument parsing only: each sub-command's module adds these to its own parser, so that no
sub-command module imports another (nor :mod:`laiflow.cli`).
"""

from __future__ import annotations

import argparse

__all__ = ["add_flow_options", "add_scale_options", "positive"]


def positive(text: str) -> float:
    """``type=`` of an option that takes a positive finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def add_scale_options(p: argparse.ArgumentParser) -> None:
    """``--plant-height`` | ``--scale``, ``--up`` and the planting geometry of the agronomic LAI."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--plant-height",
        type=positive,
        metavar="M",
        help="real height in metres of the tallest plant above the soil (Eq. 8 scaling)",
    )
    g.add_argument(
        "--scale",
        type=positive,
        metavar="M_PER_UNIT",
        help="metres per input unit, when known (e.g. 0.001 for millimetres)",
    )
    p.add_argument("--up", metavar="AXIS", help="up direction in input axes: x, y, z, -x, -y or -z")
    p.add_argument("--row-spacing", type=positive, metavar="M", help="row spacing in metres (agronomic LAI)")
    p.add_argument("--plant-spacing", type=positive, metavar="M", help="in-row plant spacing in metres (agronomic LAI)")
    p.add_argument(
        "--ground-area", type=positive, metavar="M2", help="ground area in m2 the plants occupy (agronomic LAI)"
    )


def add_flow_options(p: argparse.ArgumentParser) -> None:
    """``--flow`` and the repeatable ``--set STAGE.PARAM=VALUE``."""
    p.add_argument("--flow", default="laiflow", help="built-in flow name or YAML path (default: laiflow)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="STAGE.PARAM=VALUE",
        help="override a stage parameter, e.g. --set area.som.rows=24 (repeatable)",
    )
