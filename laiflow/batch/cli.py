"""``laiflow batch``: parsing and printing only; the work is :func:`laiflow.batch.run_batch`.

Exit codes: 0 every input ok (or skipped as already done), 2 any input was bad input
(unreadable or corrupt file, a stage that cannot work on it) or the batch itself was
misused, 1 other failures (a stage crashed, a worker died), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_batch_parser", "cmd_batch"]


def add_batch_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``batch`` sub-command to ``laiflow``'s sub-parsers and return it."""
    from laiflow.cli import add_flow_options, add_scale_options

    b = subparsers.add_parser("batch", help="run a flow on many point clouds on Dask (resumable)")
    b.add_argument("inputs", nargs="+", metavar="INPUT", help="point-cloud files, folders and globs (quote globs)")
    add_flow_options(b)
    add_scale_options(b)
    b.add_argument(
        "--heights",
        metavar="CSV",
        help="per-input scale: CSV with columns input,plant_height_m (or input,scale_m_per_unit)",
    )
    b.add_argument(
        "--out",
        default="laiflow-out",
        metavar="DIR",
        help="output folder: DIR/<input stem>/, DIR/summary.csv, DIR/errors.csv (default laiflow-out)",
    )
    b.add_argument("--workers", type=int, metavar="N", help="workers of the local Dask cluster (default: one per core)")
    b.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    b.add_argument("--recursive", action="store_true", help="also take point clouds in sub-folders of folder inputs")
    b.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    b.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="draw the progress bar (default: when stderr is a terminal)",
    )
    return b


def cmd_batch(args: argparse.Namespace) -> int:
    """Run ``laiflow batch``; returns the exit code."""
    from laiflow.batch.runner import run_batch
    from laiflow.errors import UsageError

    if args.heights is not None and (args.plant_height is not None or args.scale is not None):
        raise UsageError("give one of --plant-height, --scale or --heights, not several (the scale would be set twice)")
    summary = run_batch(
        args.inputs,
        flow=args.flow,
        out=args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        plant_height=args.plant_height,
        heights_csv=args.heights,
        scale=args.scale,
        overrides=args.overrides,
        progress=args.progress,
        recursive=args.recursive,
        seed=args.seed,
        up=args.up,
        row_spacing=args.row_spacing,
        plant_spacing=args.plant_spacing,
        ground_area=args.ground_area,
        announce=lambda msg: print(f"laiflow batch: {msg}", file=sys.stderr, flush=True),
    )
    for o in summary.failed:
        print(f"failed: {o.input}: {o.reason}", file=sys.stderr)
    print(summary.line())
    return summary.exit_code
