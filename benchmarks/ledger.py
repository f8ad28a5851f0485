"""Sensitivity of the method's constants, for the ledger of docs/method.md (issue 26, section 3).

    python benchmarks/ledger.py [--budget-min 35] [--jobs 2] [--only NAME ...]
    python benchmarks/ledger.py --wide-windows 2 3      # WIDE_WINDOWS on the tune family
    python benchmarks/ledger.py --fill                  # rewrite the ledger's last column only

Sensitivity: every constant of :data:`CONSTANTS` (the ones issue 26 names as tuned first) runs the
default flow at its value x 0.5 and x 2 on one scene of each test family (the cheapest:
:data:`SCENES`; ``test-field`` is skipped, it is large), ``plant_height`` the tallest true plant,
and the worst |total leaf area error| and the worst median per-leaf error over those scenes (and
the largest change of either on one scene against the defaults) are written to
``docs/ledger-sensitivity.json``; ``--fill`` copies it into the ledger. A stage parameter is
changed through ``laiflow.run(..., overrides=["stage.param=value"])``, a module constant by setting
the module attribute in the worker process before the run (only constants the code reads at call
time are listed), a keyword default by setting the function's default (only where no caller
passes it). These are test scenes: the figures are a
report, never a reason to change a value (that would be choosing on a test family).

``--wide-windows A B``: ``laiflow.geometry.leaf.margins.WIDE_WINDOWS`` at each value on the
``tune`` family (the only data constants are chosen on), default flow, plant height given:
per-scene median per-leaf error and signed total error, written to
``docs/ledger-wide-windows.json``.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import math
import re
import sys
import tempfile
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "ledger-sensitivity.json"
WIDE_OUT = REPO / "docs" / "ledger-wide-windows.json"
METHOD = REPO / "docs" / "method.md"

#: The cheapest scene of each test family (family, scene name); test-field is skipped (large).
SCENES = [
    ("test-shape", "arching-exp2-s1000"),
    ("test-scan", "mvs-pose-exp2-s2000"),
    ("test-phone", "soil-today-s4002"),
]

#: (ledger name, kind, target, integer?) in measuring order: issue 26's tuned constants first.
#: kind "param": a stage parameter (target "stage.param"); "module": a module attribute
#: (target "module:ATTR") read at call time, or a keyword default (target "module:function(param)").
CONSTANTS: list[tuple[str, str, str, bool]] = [
    ("leaf.margins.WIDE_WINDOWS", "module", "laiflow.geometry.leaf.margins:WIDE_WINDOWS", False),
    ("leaf.margins.BLUR_MIN_SPACINGS", "module", "laiflow.geometry.leaf.margins:BLUR_MIN_SPACINGS", False),
    ("leaf.margins.BLEND_FROM", "module", "laiflow.geometry.leaf.margins:BLEND_FROM", False),
    ("leaf.margins.FULL_SIDES", "module", "laiflow.geometry.leaf.margins:FULL_SIDES", True),
    ("leaf.fit.CURL_SHRINK", "module", "laiflow.geometry.leaf.fit:CURL_SHRINK", False),
    ("leaf.fit.FIT_POINTS_PER_KNOT", "module", "laiflow.geometry.leaf.fit:FIT_POINTS_PER_KNOT", True),
    ("segment.skf.leaf_base_reach", "param", "segment.skf.leaf_base_reach", False),
    ("segment.skf.stem_top_offset", "param", "segment.skf.stem_top_offset", False),
    ("segment.skf.rounds", "param", "segment.skf.rounds", True),
    ("segment.skf.min_free_leaf_length", "param", "segment.skf.min_free_leaf_length", False),
    (
        "skeleton.level_sets.LEVEL_SET_MAX_BEND_DEG",
        "module",
        "laiflow.geometry.skeleton.level_sets:LEVEL_SET_MAX_BEND_DEG",
        False,
    ),
    ("skeleton.level_set.normal_weight", "param", "skeleton.level_set.normal_weight", False),
    ("plants.stems.below_foot_spacing", "param", "plants.stems.below_foot_spacing", False),
    ("segment.skf.max_stub_length", "param", "segment.skf.max_stub_length", False),
    ("segment.skf.max_skip", "param", "segment.skf.max_skip", True),
    ("leaf.outline.ALPHA_SPACINGS", "module", "laiflow.geometry.leaf.outline:ALPHA_SPACINGS", False),
    ("leaf.outline.BLUR_BAND_SPACINGS", "module", "laiflow.geometry.leaf.outline:BLUR_BAND_SPACINGS", False),
    ("area.som.GRADING", "module", "laiflow.geometry.area.som:GRADING", False),
    ("area.batch_som.COLUMNS", "module", "laiflow.geometry.area.batch_som:COLUMNS", True),
    ("area.batch_som.MIN_ROWS", "module", "laiflow.geometry.area.batch_som:MIN_ROWS", True),
    ("area.batch_som.MIN_POINTS_PER_NODE", "module", "laiflow.geometry.area.batch_som:MIN_POINTS_PER_NODE", True),
    ("leaf.working_set.SLAB_NEIGHBOURS", "module", "laiflow.geometry.leaf.working_set:SLAB_NEIGHBOURS", True),
    ("segment.skf.d_threshold", "param", "segment.skf.d_threshold", False),
    ("segment.skf.sigma", "param", "segment.skf.sigma", False),
    ("segment.skf.alpha", "param", "segment.skf.alpha", False),
    ("segment.skf.min_leaf_length", "param", "segment.skf.min_leaf_length", False),
    ("segment.skf.max_stem_tilt_deg", "param", "segment.skf.max_stem_tilt_deg", False),
    ("segment.skf.min_leaf_points", "param", "segment.skf.min_leaf_points", True),
    ("denoise.statistical_outlier.k", "param", "denoise.statistical_outlier.k", True),
    ("denoise.statistical_outlier.std_ratio", "param", "denoise.statistical_outlier.std_ratio", False),
    ("cluster.euclidean.tolerance_spacing", "param", "cluster.euclidean.tolerance_spacing", False),
    ("cluster.euclidean.min_points", "param", "cluster.euclidean.min_points", True),
    ("ground.ransac_plane.threshold_spacing", "param", "ground.ransac_plane.threshold_spacing", False),
    ("skeleton.level_sets.NORMAL_NEIGHBOURS", "module", "laiflow.geometry.skeleton.level_sets:NORMAL_NEIGHBOURS", True),
    # not tuned or of unknown origin, in the default flow
    ("cluster.euclidean.min_extent_m", "param", "cluster.euclidean.min_extent_m", False),
    ("cluster.euclidean.min_height_m", "param", "cluster.euclidean.min_height_m", False),
    ("ground.ransac_plane.iterations", "param", "ground.ransac_plane.iterations", True),
    ("ground.plane._SAMPLE", "module", "laiflow.geometry.ground.plane:_SAMPLE", True),
    ("ground.plane._TOP", "module", "laiflow.geometry.ground.plane:_TOP", True),
    ("ground.plane._FINAL", "module", "laiflow.geometry.ground.plane:_FINAL", True),
    ("ground.plane._EVAL", "module", "laiflow.geometry.ground.plane:_EVAL", True),
    ("ground.plane._ALIGN_POINTS", "module", "laiflow.geometry.ground.plane:_ALIGN_POINTS", True),
    ("ground.plane.BASE_PERCENTILE", "module", "laiflow.geometry.ground.plane:BASE_PERCENTILE", False),
    ("ground.ransac._SLAB", "module", "laiflow.geometry.ground.ransac:_SLAB", False),
    ("ground.ransac._PER_DIRECTION", "module", "laiflow.geometry.ground.ransac:_PER_DIRECTION", True),
    ("ground.acceptance._STABLE", "module", "laiflow.geometry.ground.acceptance:_STABLE", False),
    ("segment.fragments.CROSSING_SAMPLE", "module", "laiflow.geometry.segment.fragments:CROSSING_SAMPLE", True),
    ("skeleton.level_sets._K12_OVER_NN", "module", "laiflow.geometry.skeleton.level_sets:_K12_OVER_NN", False),
    ("plants.stems.max_points", "param", "plants.stems.max_points", True),
    ("skeleton.level_set.max_points", "param", "skeleton.level_set.max_points", True),
    # keyword defaults issue 26 names as tuned (no caller passes them: the default is patched)
    (
        "segment.fragments.merge_fragments(max_gap)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(max_gap)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(gap_widths)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(gap_widths)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(max_turn)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(max_turn)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(max_offset)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(max_offset)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(offset_widths)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(offset_widths)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(overlap_widths)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(overlap_widths)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(together_widths)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(together_widths)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(filled_widths)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(filled_widths)",
        False,
    ),
    (
        "segment.fragments.merge_fragments(filled_void)",
        "module",
        "laiflow.geometry.segment.fragments:merge_fragments(filled_void)",
        False,
    ),
    ("segment.trunk._trim_top(max_rise)", "module", "laiflow.geometry.segment.trunk:_trim_top(max_rise)", False),
    (
        "plants.stems.find_stems(max_foot_rise)",
        "module",
        "laiflow.geometry.plants.stems:find_stems(max_foot_rise)",
        False,
    ),
    (
        "skeleton.level_sets.build_skeleton(stem_clearance)",
        "module",
        "laiflow.geometry.skeleton.level_sets:build_skeleton(stem_clearance)",
        False,
    ),
    ("leaf.margins.margin_blur(iterations)", "module", "laiflow.geometry.leaf.margins:margin_blur(iterations)", True),
    (
        "area.som.supported_cells(reach_spacings)",
        "module",
        "laiflow.geometry.area.som:supported_cells(reach_spacings)",
        False,
    ),
]

#: Scaled values outside a constant's meaningful range: measured all the same, and said so.
OUT_OF_RANGE = {
    ("leaf.margins.BLEND_FROM", "2"): "outside its 0-1 range",
    ("ground.acceptance._STABLE", "2"): "a median abs cos over 1: never met",
}


def _default_value(kind: str, target: str) -> Any:
    if kind == "module" and "(" in target:
        mod, attr = target.split(":")
        func_name, param = attr.rstrip(")").split("(")
        return inspect.signature(getattr(importlib.import_module(mod), func_name)).parameters[param].default
    if kind == "module":
        mod, attr = target.split(":")
        return getattr(importlib.import_module(mod), attr)
    from laiflow.registry import get_stage

    stage, param = target.rsplit(".", 1)
    return get_stage(stage).Params.model_fields[param].default


def _scaled(value: float, factor: float, integer: bool) -> float | int:
    if not integer:
        return float(value) * factor
    if value == 0:
        return 1 if factor > 1 else 0  # max_skip 0: "doubled" is the next step, 1
    return max(1, round(value * factor))


def _scene_file(family: str, name: str, cache: Path) -> Path:
    from laiflow.synth import write_scene
    from laiflow.synth.families import family_scenes

    path = cache / f"{re.sub(r'[^A-Za-z0-9.+-]', '_', name)}.ply"
    if not path.exists():
        spec = next(s for s in family_scenes(family) if s.name == name)
        write_scene(spec.make(), path)
    return path


def _patch(target: str, value: Any) -> Any:
    """Set ``module:ATTR`` or the keyword default ``module:function(param)``; return the old value."""
    mod, attr = target.split(":")
    m = importlib.import_module(mod)
    if "(" not in attr:
        old = getattr(m, attr)
        setattr(m, attr, value)
        return old
    func_name, param = attr.rstrip(")").split("(")
    func = getattr(m, func_name)
    kind = inspect.signature(func).parameters[param].kind
    if kind is inspect.Parameter.KEYWORD_ONLY:
        old = func.__kwdefaults__[param]
        func.__kwdefaults__[param] = value
        return old
    names = [p.name for p in inspect.signature(func).parameters.values() if p.kind is not p.KEYWORD_ONLY]
    at = names.index(param) - (len(names) - len(func.__defaults__))
    old = func.__defaults__[at]
    func.__defaults__ = func.__defaults__[:at] + (value,) + func.__defaults__[at + 1 :]
    return old


def run_one(job: tuple[str, str, str, list[str], dict[str, Any]]) -> dict[str, Any]:
    """One scene through the default flow with ``overrides`` and module ``patches``."""
    family, name, cache, overrides, patches = job
    import laiflow
    from laiflow.evaluate import compare_with_truth
    from laiflow.synth import load_truth

    saved = {}
    for target, value in patches.items():
        saved[target] = _patch(target, value)
    t0 = time.perf_counter()
    try:
        path = _scene_file(family, name, Path(cache))
        truth, labels = load_truth(path)
        result = laiflow.run(
            path, plant_height=float(truth["tallest_plant_height_m"]), overrides=overrides or None, progress=False
        )
        cmp = compare_with_truth(result, truth, labels)
        out = {
            "total_signed": (result.leaf_area_m2 or 0.0) / float(truth["total_leaf_area_m2"]) - 1.0,
            "median_leaf": cmp["median_leaf_error"],
            "recall": cmp["leaf_recall"],
            "precision": cmp["leaf_precision"],
        }
    except Exception as exc:  # a value the flow cannot run with is a result
        out = {"error": f"{type(exc).__name__}: {exc}"}
    finally:
        for target, value in saved.items():
            _patch(target, value)
    out.update(family=family, name=name, overrides=overrides, patches=patches, seconds=time.perf_counter() - t0)
    return out


def _job(family: str, name: str, cache: Path, kind: str, target: str, value: Any) -> tuple:
    if kind == "param":
        return (family, name, str(cache), [f"{target}={value}"], {})
    if kind == "module":
        return (family, name, str(cache), [], {target: value})
    return (family, name, str(cache), [], {})


def _abs(x: Any) -> float:
    return abs(float(x)) if isinstance(x, (int, float)) and math.isfinite(x) else float("nan")


def summarise(res: dict[str, Any]) -> dict[str, Any]:
    """Per constant and factor: the worst |total error| and median leaf error over the scenes (and the
    largest change of either on one scene against the defaults)."""
    base = {r["name"]: r for r in res["baseline"]}
    out = {}
    for cname, entry in res["constants"].items():
        row: dict[str, Any] = {"value": entry["value"]}
        for fac in ("0.5", "2"):
            runs = entry["runs"].get(fac, [])
            if len(runs) < len(SCENES):
                continue
            if any("error" in r for r in runs):
                row[fac] = {"error": next(r["error"] for r in runs if "error" in r)}
                continue
            dt = [_abs(r["total_signed"]) - _abs(base[r["name"]]["total_signed"]) for r in runs]
            dm = [_abs(r["median_leaf"]) - _abs(base[r["name"]]["median_leaf"]) for r in runs]
            row[fac] = {
                "scaled": entry["scaled"][fac],
                "worst_total": max(_abs(r["total_signed"]) for r in runs),
                "worst_median_leaf": max(_abs(r["median_leaf"]) for r in runs),
                "worst_total_change": max(dt, key=lambda x: abs(x) if math.isfinite(x) else -1),
                "worst_median_change": max(dm, key=lambda x: abs(x) if math.isfinite(x) else -1),
            }
        out[cname] = row
    out["baseline"] = {
        "worst_total": max(_abs(r["total_signed"]) for r in res["baseline"]),
        "worst_median_leaf": max(_abs(r["median_leaf"]) for r in res["baseline"]),
    }
    return out


def sensitivity(a: argparse.Namespace) -> int:
    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    todo = [c for c in CONSTANTS if not a.only or c[0] in a.only]
    res: dict[str, Any] = {
        "scenes": [f"{f}/{n}" for f, n in SCENES],
        "flow": "default of laiflow.run",
        "note": "test scenes: reporting only, never used to choose a value",
        "baseline": [],
        "constants": {},
    }
    previous = json.loads(Path(a.out).read_text(encoding="utf-8")) if a.only and Path(a.out).exists() else None
    if previous and previous.get("scenes") == res["scenes"] and len(previous.get("baseline", [])) == len(SCENES):
        res["baseline"] = previous["baseline"]  # the flow is deterministic: the same defaults, the same baseline
        res["constants"] = {k: v for k, v in previous["constants"].items() if k not in a.only}
    t_start = time.monotonic()
    deadline = t_start + a.budget_min * 60.0
    queue: list[tuple[str, str, tuple]] = []
    if not res["baseline"]:
        queue = [("baseline", "", _job(f, n, cache, "none", "", None)) for f, n in SCENES]
    for cname, kind, target, integer in todo:
        v = _default_value(kind, target)
        scaled = {"0.5": _scaled(v, 0.5, integer), "2": _scaled(v, 2.0, integer)}
        res["constants"][cname] = {"value": v, "target": target, "scaled": scaled, "runs": {"0.5": [], "2": []}}
        for fac, sv in scaled.items():
            for f, n in SCENES:
                queue.append((cname, fac, _job(f, n, cache, kind, target, sv)))
    res["summary"] = summarise(res) if len(res["baseline"]) == len(SCENES) else {}
    with ProcessPoolExecutor(a.jobs) as ex:
        # the scenes are written once, before anything reads them
        list(ex.map(_scene_file, [f for f, _ in SCENES], [n for _, n in SCENES], [cache] * len(SCENES)))
        pending: dict[Any, tuple[str, str]] = {}
        while queue or pending:
            while queue and len(pending) < a.jobs and time.monotonic() < deadline:
                cname, fac, job = queue.pop(0)
                pending[ex.submit(run_one, job)] = (cname, fac)
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                cname, fac = pending.pop(fut)
                r = fut.result()
                if cname == "baseline":
                    res["baseline"].append(r)
                else:
                    res["constants"][cname]["runs"][fac].append(r)
                print(f"{time.monotonic() - t_start:7.0f}s {cname} x{fac} {r['name']}: {_brief(r)}", flush=True)
            res["summary"] = summarise(res) if len(res["baseline"]) == len(SCENES) else {}
            res["wall_s"] = time.monotonic() - t_start
            Path(a.out).write_text(json.dumps(res, indent=1, default=float) + "\n", encoding="utf-8")
    print(f"wrote {a.out}")
    return 0


def _brief(r: dict[str, Any]) -> str:
    if "error" in r:
        return r["error"][:100]
    return f"total {r['total_signed']:+.4f} median leaf {r['median_leaf']:.4f} ({r['seconds']:.0f} s)"


def wide_windows(a: argparse.Namespace) -> int:
    from laiflow.synth.families import family_scenes

    cache = Path(a.cache)
    cache.mkdir(parents=True, exist_ok=True)
    scenes = [(s.family, s.name) for s in family_scenes("tune")]
    target = "laiflow.geometry.leaf.margins:WIDE_WINDOWS"
    jobs = [(f, n, str(cache), [], {target: float(v)}) for v in a.wide_windows for f, n in scenes]
    t0 = time.monotonic()
    with ProcessPoolExecutor(a.jobs) as ex:
        list(ex.map(_scene_file, [f for f, _ in scenes], [n for _, n in scenes], [cache] * len(scenes)))
        rows = []
        for r in ex.map(run_one, jobs):
            print(f"{time.monotonic() - t0:6.0f}s WIDE_WINDOWS={r['patches'][target]} {r['name']}: {_brief(r)}")
            rows.append(r)
    res = {"family": "tune", "flow": "default of laiflow.run", "constant": target, "rows": rows}
    Path(a.out_wide).write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {a.out_wide}")
    return 0


def _cell(name: str, row: dict[str, Any] | None) -> str:
    if not row or ("0.5" not in row and "2" not in row):
        return "not measured"
    parts = []
    for fac, label in (("0.5", "½"), ("2", "×2")):
        r = row.get(fac)
        if r is None:
            parts.append(f"{label}: not measured")
        elif "error" in r:
            parts.append(f"{label}: fails ({r['error'][:40]})")
        else:
            note = f", {OUT_OF_RANGE[name, fac]}" if (name, fac) in OUT_OF_RANGE else ""
            parts.append(
                f"{label} ({r['scaled']:g}{note}): total {100 * r['worst_total']:.1f}, "
                f"leaf {100 * r['worst_median_leaf']:.1f} % "
                f"(Δ {100 * r['worst_total_change']:+.1f} / {100 * r['worst_median_change']:+.1f})"
            )
    return "; ".join(parts)


def fill(a: argparse.Namespace) -> int:
    """Rewrite the last column of every ledger row from the JSON (every other cell untouched)."""
    res = json.loads(Path(a.out).read_text(encoding="utf-8")) if Path(a.out).exists() else {}
    summary = summarise(res) if len(res.get("baseline", [])) == len(SCENES) else {}
    text = METHOD.read_text(encoding="utf-8")
    head, sep, ledger = text.partition("\n## Ledger of constants\n")
    if not sep:
        print("docs/method.md has no '## Ledger of constants' section", file=sys.stderr)
        return 1
    lines = ledger.split("\n")
    for i, line in enumerate(lines):
        cells = line.split(" | ")
        if not line.startswith("| `") or len(cells) < 6:
            continue
        name = cells[0][2:].strip().strip("`")
        if not summary.get(name) and cells[-1].startswith("not measured"):
            continue  # keeps a reason already given (e.g. a keyword default has no override)
        cells[-1] = _cell(name, summary.get(name)) + " |"
        lines[i] = " | ".join(cells)
    ledger = "\n".join(lines)
    if summary:
        base = {r["name"]: r for r in res["baseline"]}
        totals = " / ".join(f"{100 * base[n]['total_signed']:+.1f}" for _, n in SCENES) + " %"
        leaves = " / ".join(f"{100 * base[n]['median_leaf']:.1f}" for _, n in SCENES) + " %"
        ledger = re.sub(
            r"Its baseline \(the defaults\) on those three scenes:.*?(?=\. These are test scenes)",
            f"Its baseline (the defaults) on those three scenes:\ntotal error {totals}, median leaf error {leaves}",
            ledger,
            count=1,
            flags=re.S,
        )
    METHOD.write_text(head + sep + ledger, encoding="utf-8")
    print(f"filled {sum(1 for n in summary if summary[n])} measured rows of {METHOD}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--budget-min", type=float, default=35.0, help="stop starting runs after this many minutes")
    ap.add_argument("--only", nargs="*", help="ledger names to measure (default: all of CONSTANTS, in order)")
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "laiflow-ledger-scenes"))
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--out-wide", default=str(WIDE_OUT))
    ap.add_argument("--wide-windows", type=float, nargs="+", help="measure WIDE_WINDOWS at these values on tune")
    ap.add_argument("--fill", action="store_true", help="only rewrite the ledger's last column from --out")
    a = ap.parse_args(argv)
    if a.fill:
        return fill(a)
    if a.wide_windows:
        return wide_windows(a)
    return sensitivity(a)


if __name__ == "__main__":
    sys.exit(main())
