"""Accuracy of laiflow on the scene families and the perturbation suite, written to docs/accuracy.md.

    python benchmarks/accuracy.py [--suite all|families|perturb] [--family NAME ...] [--flow NAME]
                                  [--jobs 2] [--no-real] [--out docs/accuracy.md]

Every scene of the chosen families (``laiflow.synth.families``: the test families first, then
``tune``, the only data any constant was chosen on) and every level of the perturbation suite
(one axis of the tune scene exp3 seed 0 at a time) runs twice:

* through the flow a user runs (``laiflow.run(path, flow, plant_height=<tallest true plant>)``:
  the file and one height, Eq. 8), compared with the exact truth;
* through the ``measure`` flow on the truth's own leaf labels (perfect segmentation), with every
  built-in area estimator side by side: the estimators' error alone.

Real Label3DMaize multi-view clouds (``../shared/data/label3dmaize``) run through the same public
call a user makes (``up="z"``, a typical height for the stage in the file name) when present.
The figure of merit of every family and every perturbation axis is its worst scene or level.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import re
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
LABEL3D = REPO.parent / "shared" / "data" / "label3dmaize"
TARGETS = {"total": 3.0, "leaf_median": 8.0, "recall": 90.0, "precision": 90.0, "lai": 5.0, "scale": 2.0}
PERFECT_TARGETS = {"leaf_median": 5.0, "total": 2.0, "small_median": 15.0}
#: Leaves under this one-sided area (m²) are "small" (the issue's top leaves under 30 cm²).
SMALL_LEAF_M2 = 0.003
#: Area estimators from plugins that take seconds per leaf: only with --all-estimators.
SLOW_ESTIMATORS = ("area.poisson_mesh", "area.ball_pivoting")
#: The stage that gives every leaf an interval (its coverage is measured when a flow has it).
INTERVAL_STAGE = "uncertainty.split_half"
#: Typical maize height by growth stage (m): the real clouds come without units, so each is
#: scaled to the typical height of its stage (from its file name) — an assumption, stated.
STAGE_HEIGHT_M = {"v6": 0.5, "v9": 0.9, "v13": 1.5, "r2": 2.2}


def targets_text() -> str:
    """The issue's targets in words."""
    t, p = TARGETS, PERFECT_TARGETS
    return (
        f"total leaf area error ≤ {t['total']} %, median per-leaf error ≤ {t['leaf_median']} %, "
        f"leaf recall and precision ≥ {t['recall']} % (IoU ≥ 0.5), plant count exact, LAI error ≤ {t['lai']} %, "
        f"scale error ≤ {t['scale']} %; with perfect leaf labels: median per-leaf error ≤ {p['leaf_median']} %, "
        f"total ≤ {p['total']} %, leaves under {SMALL_LEAF_M2 * 1e4:.0f} cm² median ≤ {p['small_median']} %"
    )


def builtin_flow_names() -> set[str]:
    from laiflow.flow.spec import builtin_flows

    return set(builtin_flows())


def default_flow() -> str:
    import laiflow

    return str(inspect.signature(laiflow.run).parameters["flow"].default)


def estimator_stages(all_estimators: bool) -> list[str]:
    from laiflow.registry import list_stages

    names = sorted(s.name for s in list_stages() if s.name.startswith("area."))
    return [n for n in names if all_estimators or n not in SLOW_ESTIMATORS]


def flow_area_stage(flow: str) -> str | None:
    from laiflow.flow.spec import load_flow

    area = [st for st in load_flow(flow).stages if st.type.startswith("area.")]
    chosen = [st for st in area if getattr(st.stage.params, "primary", None)]
    return (chosen or area or [None])[0] and (chosen or area)[0].type


def every_estimator_flow(base: str, estimators: list[str], primary: str | None) -> dict[str, Any]:
    """The built-in flow ``base`` with its area stage replaced by every estimator (``primary`` first)."""
    import yaml

    from laiflow.flow.spec import builtin_flows
    from laiflow.registry import list_stages

    raw = yaml.safe_load(builtin_flows()[base].read_text(encoding="utf-8"))
    order = sorted(estimators, key=lambda n: (n != primary, n))
    stages: list[Any] = []
    for st in raw["stages"]:
        if st["type"] == INTERVAL_STAGE:
            continue  # appended after the estimators below
        if st["type"].startswith("area."):
            if not any(s["type"].startswith("area.") for s in stages):
                stages += [{"type": n, "id": n.split(".", 1)[1], "primary": k == 0} for k, n in enumerate(order)]
        else:
            stages.append(dict(st))
    if INTERVAL_STAGE in {s.name for s in list_stages()}:
        stages.append({"type": INTERVAL_STAGE})
    return {
        "laiflow": 1,
        "name": f"{base}-every-estimator",
        "description": f"{base}, every estimator",
        "stages": stages,
    }


def _signed(est: float | None, true: float | None) -> float:
    if est is None or true is None or not true:
        return float("nan")
    return float(est) / float(true) - 1.0


def coverage(leaves: list[dict], true_of: dict[int, float], k2: float) -> tuple[int, int]:
    """(covered, with an interval): leaves whose [lo, hi] (at the true scale) holds the truth."""
    hit = n = 0
    for lf in leaves:
        t = true_of.get(int(lf["id"]))
        lo, hi = lf.get("area_lo_m2"), lf.get("area_hi_m2")
        if t is None or lo is None or hi is None:
            continue
        n += 1
        hit += lo * k2 <= t <= hi * k2
    return hit, n


def run_full(flow: Any, path: Path, truth: dict, labels: dict) -> dict[str, Any]:
    import laiflow
    from laiflow.evaluate import compare_with_truth

    t0 = time.perf_counter()
    result = laiflow.run(path, flow, plant_height=float(truth["tallest_plant_height_m"]), progress=False)
    seconds = time.perf_counter() - t0
    cmp = compare_with_truth(result, truth, labels)
    cmp.pop("instance_match")
    s_true = 1.0 / float(truth["scale_units_per_m"])
    s_est = result.data.get("scale_m_per_unit") or float("nan")
    k2 = true_scale_factor(truth, result.data)
    ok = [m for m in cmp["matches"] if m["iou"] >= 0.8 and m["area_m2"] is not None]
    matched_true = {int(m["pred"]): float(m["true_area_m2"]) for m in cmp["matches"] if m["true_area_m2"]}
    estimators = {}
    for name, est in result.data["estimators"].items():
        per = {int(lf["id"]): lf["area_m2"] for lf in est["leaves"]}
        errs = [abs(per[p] * k2 / t - 1) for p, t in matched_true.items() if per.get(p) is not None]
        estimators[name] = {
            "total_signed": _signed(est["leaf_area_m2"], truth["total_leaf_area_m2"]),
            "total_true_scale": _signed((est["leaf_area_m2"] or 0.0) * k2, truth["total_leaf_area_m2"]),
            "median_leaf_error": float(np.median(errs)) if errs else float("nan"),
        }
    hit, n_int = coverage(result.data["leaves"], matched_true, k2)
    return {
        "estimators": estimators,
        "interval_covered": hit,
        "interval_leaves": n_int,
        "seconds": seconds,
        "total_signed": _signed(result.leaf_area_m2, truth["total_leaf_area_m2"]),
        "total_true_scale": _signed((result.leaf_area_m2 or 0.0) * k2, truth["total_leaf_area_m2"]),
        "well_segmented": (
            sum(m["area_m2"] for m in ok) * k2 / sum(m["true_area_m2"] for m in ok) - 1.0 if ok else float("nan")
        ),
        "unmatched_share": max(0.0, 1.0 - sum(m["true_area_m2"] for m in cmp["matches"]) / truth["total_leaf_area_m2"]),
        "projected_signed": _signed(result.data.get("projected_leaf_area_m2"), truth.get("projected_leaf_area_m2")),
        "lai_signed": _signed(result.lai, truth.get("lai_ratio")),
        "scale_signed": _signed(s_est, s_true),
        "warnings": len(result.data.get("warnings", [])),
        **{k: v for k, v in cmp.items() if k != "matches"},
        "matches": cmp["matches"],
    }


def true_scale_factor(truth: dict, data: dict) -> float:
    """What a result's areas are multiplied by to be at the true scale: (true / estimated scale)^2."""
    return (1.0 / float(truth["scale_units_per_m"]) / (data.get("scale_m_per_unit") or float("nan"))) ** 2


def measure_given_labels(path: Path | str, truth: dict, labels: dict, flow: Any = "measure") -> Any:
    """``flow`` (a measure flow) on the scene at ``path`` with the truth's own leaf, plant and class labels."""
    import laiflow
    from laiflow.io import read

    cloud = read(path)
    fields = {
        "leaf_id": np.asarray(labels["leaf_id"]),
        "plant_id": np.asarray(labels["plant_id"]),
        "class": np.asarray(labels["cls"]).astype(np.uint8),
    }
    cloud = replace(cloud, fields={**cloud.fields, **fields})
    return laiflow.run(
        cloud,
        flow,
        plant_height=float(truth["tallest_plant_height_m"]),
        overrides=["ground.given_labels.column=class"],
        progress=False,
    )


def run_perfect(path: Path, truth: dict, labels: dict, flow_map: dict) -> dict[str, Any]:
    """The measure flow on the truth's leaf labels: every estimator, per leaf, against the truth."""
    t0 = time.perf_counter()
    result = measure_given_labels(path, truth, labels, flow_map)
    seconds = time.perf_counter() - t0
    true_area = {int(lf["id"]): float(lf["area_m2"]) for lf in truth["leaves"]}
    s_true = 1.0 / float(truth["scale_units_per_m"])
    k2 = true_scale_factor(truth, result.data)
    out: dict[str, Any] = {"seconds": seconds, "estimators": {}}
    for name, est in result.data["estimators"].items():
        per = {int(lf["id"]): lf["area_m2"] for lf in est["leaves"]}
        errs, small, pairs = [], [], []
        for lid, ta in true_area.items():
            a = per.get(lid)
            if a is None:
                continue
            e = (a * k2) / ta - 1.0
            errs.append(abs(e))
            pairs.append((ta, a * k2))
            if ta < SMALL_LEAF_M2:
                small.append(abs(e))
        tot_est = est["leaf_area_m2"]
        out["estimators"][name] = {
            "total_signed": _signed(tot_est, truth["total_leaf_area_m2"]),
            "total_true_scale": _signed((tot_est or 0.0) * k2, truth["total_leaf_area_m2"]),
            "median_leaf_error": float(np.median(errs)) if errs else float("nan"),
            "worst_leaf_error": float(np.max(errs)) if errs else float("nan"),
            "small_median": float(np.median(small)) if small else float("nan"),
            "n_small": len(small),
            "n_leaves": len(errs),
            "n_true": len(true_area),
        }
    out["scale_signed"] = _signed(result.data.get("scale_m_per_unit"), s_true)
    out["interval_covered"], out["interval_leaves"] = coverage(result.data["leaves"], true_area, k2)
    out["interval_level"] = result.data.get("interval_level")
    return out


def run_job(job: tuple[Any, str, dict]) -> dict[str, Any]:
    """One scene: generate it, write it, run the flow and the perfect-label measure."""
    spec, full_map, flow_map = job
    from laiflow.synth import load_truth, write_scene

    t0 = time.perf_counter()
    scene = spec.make()
    row: dict[str, Any] = {
        "family": spec.family,
        "name": spec.name,
        "args": spec.describe(),
        "n_points": len(scene.cloud),
        "n_plants_true": len(scene.truth["plants"]),
        "n_leaves_true": len(scene.truth["leaves"]),
        "total_true": scene.truth["total_leaf_area_m2"],
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{re.sub(r'[^A-Za-z0-9.+-]', '_', spec.name)}.ply"
        write_scene(scene, path)
        truth, labels = load_truth(path)
        try:
            row["full"] = run_full(full_map, path, truth, labels)
        except Exception as exc:  # a scene the flow cannot run is a result, not a crash of the page
            row["full"] = {"error": f"{type(exc).__name__}: {exc}"}
        try:
            row["perfect"] = run_perfect(path, truth, labels, flow_map)
        except Exception as exc:
            row["perfect"] = {"error": f"{type(exc).__name__}: {exc}"}
    row["seconds"] = time.perf_counter() - t0
    return row


def run_real(job: tuple[str, str]) -> dict[str, Any]:
    """A Label3DMaize multi-view cloud through the public call: ``laiflow.run(path, up="z", plant_height=...)``."""
    path, flow = job
    import laiflow
    from laiflow.evaluate import match_instances

    cloud = laiflow.read(path)
    label = np.asarray(cloud.fields["label"]).astype(int)
    stage = re.search(r"-(v\d+|r\d+)-", Path(path).name)
    height = STAGE_HEIGHT_M.get(stage.group(1) if stage else "", 1.0)
    t0 = time.perf_counter()
    result = laiflow.run(path, flow, up="z", plant_height=height, progress=False)
    seconds = time.perf_counter() - t0
    # The pot these greenhouse plants stand in is labelled like an organ: a label whose median
    # height is below the stem's lowest point is not a leaf (one per file here).
    z = cloud.points[:, 2]
    foot = z[label == 1].min() if (label == 1).any() else -np.inf
    pot = [int(t) for t in np.unique(label[label >= 2]) if np.median(z[label == t]) < foot]
    true_leaf = np.where((label >= 2) & ~np.isin(label, pot), label, -1)
    rows = result.cloud.row_index
    m = match_instances(result.cloud.leaf_id, true_leaf[rows], threshold=0.5, min_points=50)
    ious = [iou for _, _, iou in m.pairs]
    return {
        "file": Path(path).name,
        "n_points": len(cloud),
        "true": m.n_true,
        "pred": m.n_pred,
        "recall": m.recall,
        "precision": m.precision,
        "mean_iou": float(np.mean(ious)) if ious else float("nan"),
        "seconds": seconds,
    }


def pct(x: float | None, signed: bool = False) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    return f"{100 * x:+.1f} %" if signed else f"{100 * x:.1f} %"


def _worst_signed(vals: list[float]) -> float:
    v = [x for x in vals if np.isfinite(x)]
    return max(v, key=abs) if v else float("nan")


def _axes(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["axis"], []).append(r)
    return out


def _ok(row: dict) -> bool:
    return "error" not in row.get("full", {"error": 1})


def summary_row(label: str, rows: list[dict], primary: str) -> str:
    """One line of the summary: worst scene of each figure, then the perfect-label figures."""
    full = [r["full"] for r in rows if _ok(r)]
    failed = len(rows) - len(full)
    perf = [r["perfect"]["estimators"].get(primary, {}) for r in rows if "estimators" in r.get("perfect", {})]
    tot = _worst_signed([f["total_signed"] for f in full])
    med = max((f["median_leaf_error"] for f in full if np.isfinite(f["median_leaf_error"])), default=float("nan"))
    rec = min((f["leaf_recall"] for f in full), default=float("nan"))
    prec = min((f["leaf_precision"] for f in full), default=float("nan"))
    exact = sum(f["n_plants"] == f["n_plants_true"] for f in full)
    lai = _worst_signed([f["lai_signed"] for f in full])
    scale = _worst_signed([f["scale_signed"] for f in full])
    pmed = max((p.get("median_leaf_error", np.nan) for p in perf), default=float("nan"))
    ptot = _worst_signed([p.get("total_true_scale", np.nan) for p in perf])
    psmall = max((p["small_median"] for p in perf if np.isfinite(p.get("small_median", np.nan))), default=np.nan)
    met = (
        np.isfinite(tot)
        and abs(tot) <= TARGETS["total"] / 100
        and med <= TARGETS["leaf_median"] / 100
        and rec >= TARGETS["recall"] / 100
        and prec >= TARGETS["precision"] / 100
        and exact == len(rows)
        and abs(lai) <= TARGETS["lai"] / 100
        and abs(scale) <= TARGETS["scale"] / 100
        and not failed
    )
    pmet = (
        np.isfinite(pmed)
        and pmed <= PERFECT_TARGETS["leaf_median"] / 100
        and abs(ptot) <= PERFECT_TARGETS["total"] / 100
    )
    return (
        f"| {label} | {len(rows)}{f' ({failed} failed)' if failed else ''} | {pct(tot, True)} | {pct(med)} | "
        f"{pct(rec)} | {pct(prec)} | {exact}/{len(rows)} | {pct(lai, True)} | {pct(scale, True)} | "
        f"{'yes' if met else '**no**'} | {pct(pmed)} | {pct(ptot, True)} | {pct(psmall)} | "
        f"{'yes' if pmet else '**no**'} |"
    )


SUMMARY_HEAD = [
    "| data | scenes | total (worst) | median leaf (worst) | recall (worst) | precision (worst) | plants exact | "
    "LAI (worst) | scale (worst) | targets met | perfect labels: median leaf (worst) | total at true scale (worst) | "
    "leaves < 30 cm² median (worst) | targets met |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
]


def scene_table(rows: list[dict], primary: str, label_col: str = "scene") -> list[str]:
    """Per scene, signed: total, at true scale, well-segmented leaves, unmatched share, projected, LAI, scale."""
    L = [
        f"| {label_col} | points | plants (found / true) | total | total at true scale | leaves at IoU ≥ 0.8 "
        "(estimator) | truth share unmatched | median leaf | recall / precision | projected | LAI | scale | "
        "perfect labels: median leaf / total |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f = r["full"]
        p = r.get("perfect", {}).get("estimators", {}).get(primary, {})
        name = r.get("level_label", r["name"])
        if "error" in f:
            L.append(f"| {name} | {r['n_points']} | – | flow failed: {f['error'][:90]} |" + " |" * 9)
            continue
        L.append(
            f"| {name} | {r['n_points']} | {f['n_plants']} / {f['n_plants_true']} | {pct(f['total_signed'], True)} | "
            f"{pct(f['total_true_scale'], True)} | {pct(f['well_segmented'], True)} | {pct(f['unmatched_share'])} | "
            f"{pct(f['median_leaf_error'])} | {pct(f['leaf_recall'])} / {pct(f['leaf_precision'])} | "
            f"{pct(f['projected_signed'], True)} | {pct(f['lai_signed'], True)} | {pct(f['scale_signed'], True)} | "
            f"{pct(p.get('median_leaf_error'))} / {pct(p.get('total_true_scale'), True)} |"
        )
    return L


def estimator_table(groups: list[tuple[str, list[dict]]], estimators: list[str], key: str) -> list[str]:
    """Every estimator per family: worst median per-leaf error / worst total at the true scale (``key``: run)."""
    ids = [e.split(".", 1)[1] for e in estimators]
    L = ["| data | " + " | ".join(f"`{i}`" for i in ids) + " |", "|---|" + "---|" * len(ids)]
    for label, rs in groups:
        cells = []
        for k in ids:
            es = [r.get(key, {}).get("estimators", {}).get(k) for r in rs]
            es = [e for e in es if e]
            if not es:
                cells.append("–")
                continue
            med = max((e["median_leaf_error"] for e in es if np.isfinite(e["median_leaf_error"])), default=np.nan)
            cells.append(f"{pct(med)} / {pct(_worst_signed([e['total_true_scale'] for e in es]), True)}")
        L.append(f"| {label} | " + " | ".join(cells) + " |")
    return L


def decomposition_rows(groups: list[tuple[str, list[dict]]], primary: str) -> list[str]:
    """Per family, means over its scenes: where the total error comes from."""
    L = [
        "| data | total (mean, signed) | from the scale (≈ 2 × scale error) | truth share unmatched (segmentation) | "
        "estimator on leaves at IoU ≥ 0.8 | perfect labels: total at true scale | perfect labels: median leaf |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, rs in groups:
        full = [r["full"] for r in rs if _ok(r)]
        perf = [r["perfect"]["estimators"].get(primary, {}) for r in rs if "estimators" in r.get("perfect", {})]

        def mean(vals: list[float]) -> float:
            v = [x for x in vals if x is not None and np.isfinite(x)]
            return float(np.mean(v)) if v else float("nan")

        L.append(
            f"| {label} | {pct(mean([f['total_signed'] for f in full]), True)} | "
            f"{pct(mean([2 * f['scale_signed'] for f in full]), True)} | "
            f"{pct(mean([f['unmatched_share'] for f in full]))} | "
            f"{pct(mean([f['well_segmented'] for f in full]), True)} | "
            f"{pct(mean([p.get('total_true_scale', np.nan) for p in perf]), True)} | "
            f"{pct(mean([p.get('median_leaf_error', np.nan) for p in perf]))} |"
        )
    return L


def coverage_section(groups: list[tuple[str, list[dict]]]) -> list[str]:
    """Measured coverage of the leaf-area intervals, per family: perfect labels and the full flow."""
    groups = [("`tune` (calibrated here)" if label == "`tune`" else label, rs) for label, rs in groups]
    level = next(
        (
            r["perfect"].get("interval_level")
            for _, rs in groups
            for r in rs
            if r.get("perfect", {}).get("interval_level")
        ),
        None,
    )
    if level is None:
        return []
    L = [
        "",
        f"## Leaf-area intervals: measured coverage (nominal {100 * level:.0f} %)",
        "",
        f"`{INTERVAL_STAGE}` gives every leaf `area_lo_m2` / `area_hi_m2` (`laiflow/geometry/area/interval.py`; its "
        "one constant was calibrated on `tune` only). Coverage: the share of leaves whose interval, at the true "
        "scale, holds the true area — with perfect labels, and in the full flow on the leaves matched at IoU ≥ 0.5. "
        f"Target (issue 27): within ±10 points of {100 * level:.0f} %.",
        "",
        "| data | perfect labels: covered / leaves | coverage | full flow: covered / matched leaves | coverage |",
        "|---|---|---|---|---|",
    ]
    for label, rs in groups:
        ph = sum(r.get("perfect", {}).get("interval_covered", 0) for r in rs)
        pn = sum(r.get("perfect", {}).get("interval_leaves", 0) for r in rs)
        fh = sum(r.get("full", {}).get("interval_covered", 0) for r in rs)
        fn = sum(r.get("full", {}).get("interval_leaves", 0) for r in rs)
        L.append(
            f"| {label} | {ph} / {pn} | {pct(ph / pn if pn else float('nan'))} | {fh} / {fn} | "
            f"{pct(fh / fn if fn else float('nan'))} |"
        )
    return L


def render(res: dict[str, Any], a: argparse.Namespace, wall: float) -> str:
    from laiflow.synth.families import SCENE_FAMILIES

    fam_rows: dict[str, list[dict]] = {}
    for r in res["families"]:
        fam_rows.setdefault(r["family"], []).append(r)
    perturb = res["perturb"]
    primary = res["primary"].split(".", 1)[1] if res["primary"] else ""
    L = [
        "# Accuracy",
        "",
        f"Measured by `{res['command']}` on {platform.node() or 'this machine'} ({os.cpu_count()} cores, "
        f"Python {platform.python_version()}), {time.strftime('%Y-%m-%d')}, flow `{res['flow']}`, at commit "
        f"`{res['commit']}`: {len(res['families'])} family scenes and {len(perturb)} perturbation levels in "
        f"{wall / 60:.0f} min. Raw numbers: `docs/accuracy.json`.",
        "",
        "What is measured. Scenes come from `laiflow.synth.families` (`docs/synth.md`; `laiflow synth --family NAME "
        "OUT` writes them): the **test families** were never used to choose anything; **`tune`** (today's generator, "
        "the paper's six experiments) is the only data the method's constants were chosen on, and its figures come "
        "last, labelled as such. Each scene runs (1) through the flow as a user runs it, with the file and the "
        "tallest plant's true height (Eq. 8) and nothing else, and (2) with **perfect labels**: the `measure` flow on "
        "the truth's own leaf labels, every area estimator side by side, compared at the true scale (the estimator's "
        "error alone). Truth areas are of whole leaves, including what no camera saw. The figure of merit of a family "
        "or a perturbation axis is its **worst** scene or level: signed errors show the worst by magnitude.",
        "",
        f"Targets (issue 26): {targets_text()}. The paper reported 2.8–7.6 % total leaf-area error on artificial "
        "plants in a lab (Zermas et al., Table I); the scenes here are other scenes, so no column compares with it.",
        "",
        "## Summary: worst scene of each family, worst level of the perturbation suite",
        "",
        *SUMMARY_HEAD,
    ]
    for name in [n for n in SCENE_FAMILIES if n != "tune"]:
        if name in fam_rows:
            L.append(summary_row(f"`{name}`", fam_rows[name], primary))
    if perturb:
        L.append(summary_row("perturbation suite (exp3 seed 0, every level)", perturb, primary))
    if "tune" in fam_rows:
        L.append(summary_row("`tune` (constants chosen here)", fam_rows["tune"], primary))
    groups = [(f"`{n}`", fam_rows[n]) for n in SCENE_FAMILIES if n != "tune" and n in fam_rows]
    groups += [("perturbation suite", perturb)] if perturb else []
    groups += [("`tune`", fam_rows["tune"])] if "tune" in fam_rows else []
    L += [
        "",
        "## Where the error comes from (means over each family's scenes)",
        "",
        "The scale moves the total by about twice its own error (Eq. 8: areas scale with s²); the truth share no "
        "prediction matched at IoU ≥ 0.5 is what segmentation loses; the estimator column is its error on the "
        "leaves segmented well (at the true scale); the perfect-label columns are the estimator alone on every leaf.",
        "",
        *decomposition_rows(groups, primary),
    ]
    if perturb:
        L += [
            "",
            "## Perturbation suite: one axis at a time (`--suite perturb`)",
            "",
            "The tune scene exp3 seed 0 with one axis moved (`laiflow.synth.families.PERTURBATIONS`). Signed errors; "
            "'total at true scale' removes the scale's error (areas scale with s²); 'leaves at IoU ≥ 0.8' is the "
            "estimator on well-segmented leaves; 'truth share unmatched' the leaf area no prediction matched at "
            "IoU ≥ 0.5 (segmentation losses).",
            "",
            *scene_table(perturb, primary, "axis: level"),
            "",
            "Worst level per axis (total, signed): "
            + ", ".join(
                f"{axis} {pct(_worst_signed([r['full'].get('total_signed', np.nan) for r in by_axis]), True)}"
                for axis, by_axis in _axes(perturb).items()
            )
            + ".",
        ]
    for name, fam in SCENE_FAMILIES.items():
        if name not in fam_rows:
            continue
        title = f"## `{name}`" + (" — the data the constants were chosen on" if fam.role == "tune" else "")
        seeds = sorted({r["args"].get("seed") for r in fam_rows[name]})
        L += [
            "",
            title,
            "",
            f"{fam.description}. Seeds {', '.join(str(s) for s in seeds)}; scenes and their arguments in "
            "`laiflow/synth/families.py`.",
            "",
            *scene_table(fam_rows[name], primary),
        ]
    ests = res["estimators"]
    L += [
        "",
        "## Every estimator, with perfect labels and in the full flow",
        "",
        "Each built-in area estimator (plugins that take seconds per leaf only with `--all-estimators`) side by "
        "side on the same leaves: with perfect labels (the `measure` flow on the truth's leaf labels, every leaf), "
        "and in the full flow (the same run as above, on the leaves matched at IoU ≥ 0.5). Cells: worst median "
        "per-leaf error / worst total at the true scale (signed) over the family's scenes. "
        f"`{primary}` is the default flow's estimator; `som` is the paper's SOM as the `paper` flow runs it.",
        "",
        "Perfect labels:",
        "",
        *estimator_table(groups, ests, "perfect"),
        "",
        "Full flow:",
        "",
        *estimator_table(groups, ests, "full"),
    ]
    L += coverage_section(groups)
    real = res["real"]
    if real:
        from segmentation_real import DEVELOPMENT_NOTE  # a script beside this one (benchmarks/ is on the path)

        L += [
            "",
            "## Real maize: Label3DMaize multi-view clouds through the user's path",
            "",
            f"`laiflow.run(FILE, '{res['flow']}', up='z', plant_height=H)` — what `laiflow run FILE --up z "
            "--plant-height H` does: z is up (the README: the stem axis is close to ±z; each plant stands along +z, "
            "as a user sees on opening the file) and H a typical height for the growth stage "
            f"in the file name ({', '.join(f'{k} {v} m' for k, v in STAGE_HEIGHT_M.items())}; the files have no "
            "units). Nothing else is known to the flow. A predicted leaf matches a labelled organ (label ≥ 2; the pot "
            "the plant stands in, labelled like an organ, is not a leaf) at IoU ≥ 0.5; organs under 50 points are not "
            "counted. The handheld clouds, and the path that takes the up axis from the truth's stem labels, are "
            "in `docs/segmentation.md` (`benchmarks/segmentation_real.py`).",
            "",
            DEVELOPMENT_NOTE,
            "",
            "| file | points | labelled leaves | predicted | recall | precision | mean matched IoU | seconds |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in real:
            if "error" in r:
                L.append(f"| {r['file']} | – | – | – | flow failed: {r['error'][:80]} | | | |")
                continue
            L.append(
                f"| {r['file']} | {r['n_points']} | {r['true']} | {r['pred']} | {pct(r['recall'])} | "
                f"{pct(r['precision'])} | {r['mean_iou']:.2f} | {r['seconds']:.0f} |"
            )
        ok = [r for r in real if "error" not in r]
        rec, prec = np.mean([r["recall"] for r in ok]), np.mean([r["precision"] for r in ok])
        L.append(f"| mean | | | | {pct(rec)} | {pct(prec)} | {np.nanmean([r['mean_iou'] for r in ok]):.2f} | |")
    return "\n".join(L) + "\n"


def _commit() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "laiflow"], cwd=REPO, capture_output=True, text=True)
        return out.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    from laiflow.synth.families import SCENE_FAMILIES, family_scenes, perturbation_scenes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", choices=["all", "families", "perturb"], default="all")
    ap.add_argument(
        "--family", nargs="*", default=None, help=f"families to run (default all: {', '.join(SCENE_FAMILIES)})"
    )
    ap.add_argument("--flow", default=None, help="the flow to measure (default: laiflow.run's default)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--all-estimators", action="store_true", help="also the slow plugin estimators (Poisson, BPA)")
    ap.add_argument("--out", default=str(REPO / "docs" / "accuracy.md"))
    a = ap.parse_args(argv)
    flow = a.flow or default_flow()
    for f in a.family or []:
        if f not in SCENE_FAMILIES:
            ap.error(f"unknown family {f!r}: choose from {', '.join(SCENE_FAMILIES)}")
    families = (a.family or list(SCENE_FAMILIES)) if a.suite in ("all", "families") else []
    ests = estimator_stages(a.all_estimators)
    primary = flow_area_stage(flow)
    flow_map = every_estimator_flow("measure", ests, primary)
    full_map = every_estimator_flow(flow, ests, primary) if flow in builtin_flow_names() else flow
    specs = [s for f in families for s in family_scenes(f)]
    levels = perturbation_scenes() if a.suite in ("all", "perturb") else []
    jobs = [(s, full_map, flow_map) for s in specs] + [(s, full_map, flow_map) for _, _, s in levels]
    cmd = "python benchmarks/accuracy.py" + (f" --suite {a.suite}" if a.suite != "all" else "")
    cmd += (f" --family {' '.join(a.family)}" if a.family else "") + (f" --flow {a.flow}" if a.flow else "")
    cmd += " --no-real" if a.no_real else ""
    t0 = time.perf_counter()
    from tqdm import tqdm

    real_files = sorted(str(p) for p in (LABEL3D / "multiview").glob("*.txt")) if not a.no_real else []
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(tqdm(ex.map(run_job, jobs), total=len(jobs), desc="scenes", unit="scene"))
        real = list(tqdm(ex.map(run_real, [(p, flow) for p in real_files]), total=len(real_files), desc="real"))
    wall = time.perf_counter() - t0
    for r, (axis, level, _) in zip(rows[len(specs) :], levels):
        r["axis"], r["level"], r["level_label"] = axis, level, f"{axis}: {level}"
    res = {
        "command": cmd,
        "flow": flow,
        "commit": _commit(),
        "primary": primary,
        "estimators": ests,
        "families": rows[: len(specs)],
        "perturb": rows[len(specs) :],
        "real": real,
        "seconds": wall,
    }
    out = Path(a.out)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1, default=float))
    text = render(res, a, wall)
    out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
