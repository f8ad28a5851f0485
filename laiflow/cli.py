"""The ``laiflow`` command line: argument parsing and printing only.

Exit codes: 0 success, 2 bad input or usage (``laiflow: error: ...`` on stderr),
1 internal error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from laiflow.cli_options import add_flow_options, add_scale_options, positive
from laiflow.errors import LaiflowError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, like every other usage error
        self.print_usage(sys.stderr)
        sys.stderr.write(f"laiflow: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from laiflow._version import __version__

    p = _Parser(prog="laiflow", description="Leaf area and LAI of corn plants from 3D point clouds.")
    p.add_argument("--version", action="version", version=f"laiflow {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log more (-vv for debug)")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", help="run a flow on a point cloud and write its results")
    r.add_argument(
        "input", help="point cloud (PLY, PCD, XYZ/TXT/CSV, LAS/LAZ, NPY/NPZ, E57) or mesh (OBJ, GLB/glTF, PLY)"
    )
    add_flow_options(r)
    add_scale_options(r)
    r.add_argument("--out", metavar="DIR", help="output folder (default ./laiflow-out/<input stem>/)")
    r.add_argument("--format", help="input format, overriding the file extension")
    r.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    r.add_argument("--json", action="store_true", help="print result.json instead of the table")
    m = r.add_mutually_exclusive_group()
    m.add_argument("--mesh-points", type=int, metavar="N", help="a mesh input: sample N points on its surface")
    m.add_argument("--mesh-spacing", type=positive, metavar="UNITS", help="a mesh input: one point per UNITS^2")
    r.add_argument(
        "--labels",
        metavar="COLUMN",
        help="with --flow measure: the integer column of each point's leaf id (default leaf_id; negative: no leaf)",
    )
    r.add_argument(
        "-q",
        "--quiet",
        dest="progress",
        action="store_false",
        default=None,
        help="draw no progress bars (they are drawn only on a terminal anyway); warnings are still printed",
    )
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("synth", help="generate a synthetic corn scene with exact ground truth")
    s.add_argument("out", help="output cloud path (.ply, .csv or .npz); truth files go beside it")
    s.add_argument("--plants", type=int, default=None, help="number of plants (default: the layout's)")
    s.add_argument(
        "--layout", default=None, help="exp1..exp6 (the paper's Fig. 8) or grid (default exp6, or row with --plants)"
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--density", type=positive, default=1.0, help="point density factor (default 1)")
    s.add_argument(
        "--shape", default=None, help="leaf-shape model: today, arching, twisted, ruffled, section, whorl, ..."
    )
    s.add_argument(
        "--scan", default=None, help="scan model: mvs, mvs-pose, mvs-corr, phone, tls, ... (default ring MVS)"
    )
    s.add_argument("--setting", default="soil", help="soil (default), pot or plant_only")
    s.add_argument(
        "--family",
        default=None,
        help="write every scene of a family (tune, test-shape, test-scan, test-field, test-phone) into the folder OUT",
    )
    s.set_defaults(func=_cmd_synth)

    st = sub.add_parser("stages", help="list installed stages, or 'stages show NAME'")
    st.add_argument("action", nargs="?", choices=["show"], help="show one stage's parameters")
    st.add_argument("name", nargs="?", help="stage name for 'show'")
    st.add_argument("--json", action="store_true")
    st.set_defaults(func=_cmd_stages)

    d = sub.add_parser("demo", help="synthetic 6-plant scene through the default flow, compared with its truth")
    d.add_argument("--out", default="laiflow-out/demo", metavar="DIR")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--flow", default="laiflow")
    d.set_defaults(func=_cmd_demo)

    f = sub.add_parser("flows", help="list the built-in flows")
    f.add_argument("--json", action="store_true")
    f.set_defaults(func=_cmd_flows)

    from laiflow.batch.cli import add_batch_parser
    from laiflow.report.cli import add_report_parser

    add_batch_parser(sub)  # each sets its own func
    add_report_parser(sub)

    v = sub.add_parser("validate", help="validate a flow without reading any data")
    v.add_argument("flow", help="built-in flow name or YAML path")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE")
    v.set_defaults(func=_cmd_validate)
    return p


def _cmd_run(a: argparse.Namespace) -> int:
    from laiflow.api import run

    out = Path(a.out) if a.out else Path("laiflow-out") / Path(a.input).stem
    result = run(
        a.input,
        a.flow,
        plant_height=a.plant_height,
        scale=a.scale,
        up=a.up,
        row_spacing=a.row_spacing,
        plant_spacing=a.plant_spacing,
        ground_area=a.ground_area,
        seed=a.seed,
        overrides=a.overrides,
        format=a.format,
        mesh_points=a.mesh_points,
        mesh_spacing=a.mesh_spacing,
        labels=a.labels,
        progress=a.progress,
    )
    result.write(out)
    if a.json:
        print(json.dumps(result.data, indent=2))
    else:
        print(result.table())
        print(f"\nwrote {out}/result.json, leaves.csv, plants.csv, segmented.ply")
    return 0


def _cmd_synth(a: argparse.Namespace) -> int:
    from laiflow.errors import UsageError
    from laiflow.synth import make_scene, write_scene

    if a.plants is not None and a.plants < 1:
        raise UsageError(f"--plants must be at least 1, got {a.plants}")
    if a.family is not None:
        return _synth_family(a)
    from laiflow.synth import SCAN_MODELS, SETTINGS, SHAPE_MODELS

    for opt, value, known in (("--shape", a.shape, SHAPE_MODELS), ("--scan", a.scan, SCAN_MODELS)):
        if value is not None and value not in known:
            raise UsageError(f"{opt} {value!r} is not a model: choose one of {', '.join(known)}")
    if a.setting not in SETTINGS:
        raise UsageError(f"--setting {a.setting!r} is not a setting: choose one of {', '.join(SETTINGS)}")
    layout = a.layout or ("exp6" if a.plants is None else "row")
    scene = make_scene(
        layout=layout,
        n_plants=a.plants,
        seed=a.seed,
        density=a.density,
        shape=None if a.shape is None else SHAPE_MODELS[a.shape],
        scan=None if a.scan is None else SCAN_MODELS[a.scan],
        setting=a.setting,
    )
    paths = write_scene(scene, a.out)
    _print_scene(a.out, scene)
    for pth in paths:
        print(f"  {pth}")
    return 0


def _print_scene(path: Any, scene: Any) -> None:
    t = scene.truth
    print(
        f"wrote {path}: {len(scene.cloud)} points, {len(t['plants'])} plants, {len(t['leaves'])} leaves, "
        f"leaf area {t['total_leaf_area_m2']:.4f} m2, LAI ratio {t['lai_ratio']:.3f}, "
        f"tallest plant {t['tallest_plant_height_m']:.3f} m"
    )


def _synth_family(a: argparse.Namespace) -> int:
    """``laiflow synth --family NAME OUT``: every scene of the family into the folder OUT."""
    from laiflow.errors import UsageError
    from laiflow.synth import write_scene
    from laiflow.synth.families import SCENE_FAMILIES, family_scenes

    ignored = [
        o for o, v in (("--plants", a.plants), ("--layout", a.layout), ("--shape", a.shape), ("--scan", a.scan)) if v
    ]
    if ignored or a.setting != "soil" or a.seed != 0:
        raise UsageError(
            "--family fixes every scene's layout, seed, shape, scan and setting; drop "
            f"{', '.join(ignored) or '--seed/--setting'} (or write one scene without --family)"
        )
    specs = family_scenes(a.family)
    out = Path(a.out)
    if out.suffix in {".ply", ".csv", ".npz", ".txt", ".xyz", ".las", ".laz", ".pcd"}:
        raise UsageError(f"with --family, OUT is a folder (one cloud per scene), not a file: got {a.out}")
    out.mkdir(parents=True, exist_ok=True)
    fam = SCENE_FAMILIES[a.family]
    print(f"family {fam.name} ({fam.role}): {fam.description}")
    for spec in specs:
        scene = spec.make(density=a.density) if a.density != 1.0 else spec.make()
        path = out / f"{spec.name}.ply"
        write_scene(scene, path)
        _print_scene(path, scene)
    return 0


def _param_rows(cls: Any) -> list[dict[str, Any]]:
    rows = []
    for name, fld in cls.Params.model_fields.items():
        extra = fld.json_schema_extra if isinstance(fld.json_schema_extra, dict) else {}
        ann = fld.annotation
        rows.append(
            {
                "name": name,
                "type": getattr(ann, "__name__", str(ann)).replace("typing.", ""),
                "default": fld.default,
                "unit": extra.get("unit"),
                "description": fld.description or "",
            }
        )
    return rows


def _cmd_stages(a: argparse.Namespace) -> int:
    from laiflow import registry
    from laiflow.errors import UsageError

    if a.action == "show":
        if not a.name:
            raise UsageError("'laiflow stages show' needs a stage name, e.g. laiflow stages show area.som")
        cls = registry.get_stage(a.name)
        info = {
            "name": cls.name,
            "version": cls.version,
            "summary": cls.summary,
            "distribution": cls.distribution,
            "requires": list(cls.requires),
            "provides": list(cls.provides),
            "params": _param_rows(cls),
        }
        if a.json:
            print(json.dumps(info, indent=2, default=str))
            return 0
        print(f"{cls.name} {cls.version} ({cls.distribution}): {cls.summary}")
        print(f"  requires: {', '.join(cls.requires)}   provides: {', '.join(cls.provides) or '-'}")
        for r in _param_rows(cls):
            unit = f" [{r['unit']}]" if r["unit"] else ""
            print(f"  {r['name']} ({r['type']}, default {r['default']!r}){unit}: {r['description']}")
        return 0
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        infos = registry.list_stages()
    for w in caught:
        print(f"laiflow: warning: {w.message}", file=sys.stderr)
    if a.json:
        print(json.dumps([i.__dict__ for i in infos], indent=2))
        return 0
    width = max([len(i.name) for i in infos] + [4])
    for i in infos:
        status = i.summary if not i.error else "BROKEN (see warning above)"
        print(f"{i.name:<{width}}  {status}  [{i.distribution} {i.dist_version}, stage {i.version or '?'}]")
    return 0


def _cmd_flows(a: argparse.Namespace) -> int:
    import yaml

    from laiflow.flow.spec import DEFAULT_FLOW, builtin_flows

    rows = []
    for name, path in sorted(builtin_flows().items()):
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        rows.append(
            {
                "name": name,
                "default": name == DEFAULT_FLOW,
                "description": doc.get("description", ""),
                "stages": [s.get("id", s.get("type")) for s in doc.get("stages", [])],
            }
        )
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            default = " (the default)" if r["default"] else ""
            print(f"{r['name']}{default}: {r['description']}\n  {' -> '.join(r['stages'])}")
    return 0


def _cmd_validate(a: argparse.Namespace) -> int:
    from laiflow.flow.spec import load_flow

    flow = load_flow(a.flow, overrides=a.overrides)
    print(f"flow {flow.name!r} is valid: {len(flow.stages)} stages ({' -> '.join(s.id for s in flow.stages)})")
    return 0


def _cmd_demo(a: argparse.Namespace) -> int:
    from laiflow.demo import run_demo

    print(run_demo(a.out, seed=a.seed, flow=a.flow))
    return 0


def _exit_interrupted() -> NoReturn:
    """End the process with exit code 130 at once, after flushing what it printed.

    Leaf threads and native libraries' threads may still be inside a long computation
    whose result is of no use any more: a normal exit would wait for the leaf threads
    (seconds per leaf), and SciPy's daemon workers running C code while the interpreter
    shuts down have crashed it (SIGSEGV instead of 130). Temporary files were removed
    while the KeyboardInterrupt unwound the stack.
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(130)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``laiflow`` command line on ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Called without ``argv``, as the ``laiflow`` command and ``python -m laiflow`` call it,
    an interrupt (Ctrl-C) ends the process with exit code 130 at once instead of returning.
    """
    parser = build_parser()
    a = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(a.verbose, 2)
    logging.basicConfig(level=level, format="laiflow: %(levelname)s: %(message)s")
    if not a.command:
        parser.print_help()
        return 2
    try:
        return a.func(a)
    except LaiflowError as exc:
        text = str(exc)
        first, _, rest = text.partition("\n")
        if exc.exit_code == 1:  # a stage crashed: a bug, not the user's input
            hint = "" if a.debug else " (rerun with --debug for the traceback)"
            sys.stderr.write(f"laiflow: internal error: {first}{hint}\n")
        else:
            sys.stderr.write(f"laiflow: error: {first}\n")
        if rest:
            sys.stderr.write(rest + "\n")
        if a.debug and exc.__cause__ is not None:
            import traceback

            traceback.print_exception(exc.__cause__)
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("laiflow: interrupted; no result was written\n")
        if argv is None:  # the laiflow process itself: end it now (see _exit_interrupted)
            _exit_interrupted()
        return 130
    except Exception as exc:
        if a.debug:
            raise
        sys.stderr.write(
            f"laiflow: internal error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback)\n"
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
