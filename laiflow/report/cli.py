"""``laiflow report`` argument parsing; wired into :mod:`laiflow.cli` by one line.

``add_report_parser(sub)`` in ``build_parser``: the sub-command sets ``func`` to :func:`cmd_report`,
which ``main`` calls.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from laiflow.cli_options import add_flow_options, add_scale_options

__all__ = ["add_report_parser", "cmd_report", "parse_params"]


def add_report_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``report`` sub-command to ``subparsers`` and return its parser (``func``: :func:`cmd_report`)."""
    p = subparsers.add_parser(
        "report",
        help="run the report notebook on each input: HTML pages with figures, tables and an index",
        description="For each input: run the flow in the report notebook (papermill), write the executed "
        "notebook, a self-contained HTML page and the run's results into OUT/<name>/, and "
        "OUT/index.html linking them with their headline numbers.",
    )
    p.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="point clouds (a truth file beside a synthetic one adds its errors)"
    )
    add_flow_options(p)
    add_scale_options(p)
    p.add_argument("--out", default="laiflow-report", metavar="DIR", help="output folder (default ./laiflow-report)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    p.add_argument(
        "--param",
        dest="params",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="another report-notebook parameter, e.g. --param image_width=600 (repeatable)",
    )
    p.add_argument("--notebook", metavar="IPYNB", help="a report notebook of your own instead of the built-in one")
    p.add_argument(
        "--heights",
        metavar="CSV",
        help="per-input scale, as for laiflow batch: CSV with columns input,plant_height_m (or input,scale_m_per_unit)",
    )
    p.add_argument("--recursive", action="store_true", help="also take point clouds in sub-folders of folder inputs")
    p.add_argument(
        "-q",
        "--quiet",
        dest="progress",
        action="store_false",
        default=None,
        help="draw no progress bar over the inputs (it is drawn only on a terminal anyway)",
    )
    p.set_defaults(func=cmd_report)
    return p


def parse_params(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings to a dict; values are read as YAML scalars (numbers, true, null)."""
    import yaml

    from laiflow.errors import UsageError

    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip().isidentifier():
            raise UsageError(f"--param {item!r}: expected NAME=VALUE, e.g. --param image_width=600")
        try:
            out[name.strip()] = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            out[name.strip()] = value
    return out


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``laiflow report``; print one line per input and the index path. 0 when all succeed."""
    from laiflow.errors import LaiflowError
    from laiflow.report.report import make_reports

    params: dict[str, Any] = {
        "flow": args.flow,
        "plant_height": args.plant_height,
        "scale": args.scale,
        "up": args.up,
        "row_spacing": args.row_spacing,
        "plant_spacing": args.plant_spacing,
        "ground_area": args.ground_area,
        "overrides": list(args.overrides),
        "seed": args.seed,
    }
    params.update(parse_params(args.params))
    # Cheap checks first: an unknown notebook parameter stops everything before the inputs are read.
    from pathlib import Path

    from laiflow.report.report import check_parameters, report_notebook

    check_parameters(
        Path(args.notebook) if args.notebook else report_notebook(), {"input_path": "", "out_dir": "", **params}
    )
    # Inputs, folders, globs and the heights CSV are read exactly as laiflow batch reads them.
    from laiflow.batch.inputs import plan_inputs

    plan = plan_inputs(
        args.inputs,
        recursive=args.recursive,
        plant_height=args.plant_height,
        scale=args.scale,
        heights_csv=args.heights,
        exclude=args.out,
    )
    per_input = [{"plant_height": b.plant_height, "scale": b.scale} for b in plan]
    entries, index = make_reports(
        [str(b.path) for b in plan],
        args.out,
        parameters=params,
        notebook=args.notebook,
        names=[b.name for b in plan],
        per_input=per_input,
        progress=args.progress,
    )
    for e in entries:
        if e.ok:
            n = e.numbers
            ratio = n.get("paper_lai_ratio", n.get("lai"))
            ratio_text = "-" if ratio is None else f"{ratio:.3f}"
            area = "-" if n.get("leaf_area_m2") is None else f"{n['leaf_area_m2']:.4f}"
            ground = n.get("lai_ground")
            ground_text = (
                "" if ground is None else f", LAI per ground area {ground:.3f} ({n.get('ground_area_source')})"
            )
            print(
                f"{e.name}: leaf area {area} m2, paper's A_GL/A_PGL {ratio_text}{ground_text}, "
                f"{n.get('n_plants')} plants, {n.get('n_leaves')} leaves -> {e.html}"
            )
        else:
            print(f"{e.name}: FAILED: {e.error}", file=sys.stderr)
    print(f"index: {index}")
    failed = [e for e in entries if not e.ok]
    if failed:
        raise LaiflowError(f"{len(failed)} of {len(entries)} reports failed (first: {failed[0].error}); see {index}")
    return 0
