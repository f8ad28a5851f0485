"""Accuracy of laiflow against exact truth, written to docs/accuracy.md.

    python benchmarks/accuracy.py [--flow paper|compare-area] [--seeds 5] [--first-seed 0] [--jobs 2] [--out docs/accuracy.md]

For each of the paper's six experiments (Fig. 8: 1-6 plants, 22-inch rows, experiment 5
with a seeding gap) and each seed, a synthetic scene is generated (multi-view-stereo-like
sampling with occlusion, depth noise, holes, floaters, tilt and an arbitrary SfM scale), the
flow runs with the tallest plant's real height (Eq. 8), and the result is compared with
the exact truth. Real Label3DMaize clouds (../shared/data/label3dmaize) give leaf-instance
recall against manual labels when present.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
LABEL3D = REPO.parent / "shared" / "data" / "label3dmaize"
EXPERIMENTS = ["exp1", "exp2", "exp3", "exp4", "exp5", "exp6"]
PAPER_ERROR = {"exp1": 6.59, "exp2": 2.82, "exp3": 6.57, "exp4": 7.62, "exp5": 6.81, "exp6": 5.62}
TARGETS = {"total": 3.0, "leaf_median": 8.0, "recall": 90.0, "precision": 90.0, "lai": 5.0, "scale": 2.0}


def targets_text() -> str:
    """The issue's targets in words (shared by every accuracy page)."""
    t = TARGETS
    return (
        f"total leaf area error ≤ {t['total']} %, median per-leaf error ≤ {t['leaf_median']} %, "
        f"leaf recall and precision ≥ {t['recall']} % (IoU ≥ 0.5), plant count exact, LAI error ≤ {t['lai']} %, "
        f"scale error ≤ {t['scale']} %"
    )


def run_scene(job: tuple[str, int, str]) -> dict[str, Any]:
    layout, seed, flow = job
    import laiflow
    from laiflow.evaluate import compare_with_truth
    from laiflow.synth import load_truth, make_scene, write_scene

    scene = make_scene(layout=layout, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{layout}-{seed}.ply"
        write_scene(scene, path)
        truth, labels = load_truth(path)
        t0 = time.perf_counter()
        result = laiflow.run(path, flow, plant_height=float(truth["tallest_plant_height_m"]), progress=False)
        seconds = time.perf_counter() - t0
    cmp = compare_with_truth(result, truth, labels)
    cmp.pop("instance_match")
    # Per-plant table (Table I): match predicted plants to true plants by base position.
    plants = []
    inv = np.linalg.inv(np.asarray(truth["transform"], float))
    s_true = float(truth["scale_units_per_m"])
    for tp in truth["plants"]:
        plants.append({"id": tp["id"], "true_area_m2": tp["leaf_area_m2"], "est_area_m2": None})
    pred_bases = []
    for p in result.data["plants"]:
        b = np.r_[np.asarray(p["base"], float), 1.0]
        pred_bases.append((inv @ b)[:3])
    for p, b in zip(result.data["plants"], pred_bases):
        d = [np.hypot(*(np.asarray(tp["base_m"][:2]) - b[:2])) for tp in truth["plants"]]
        j = int(np.argmin(d)) if d else -1
        if j >= 0 and d[j] < 0.15:
            cur = plants[j]["est_area_m2"] or 0.0
            plants[j]["est_area_m2"] = cur + (p["leaf_area_m2"] or 0.0)
    estimators = {k: v["leaf_area_m2"] for k, v in result.data["estimators"].items()}
    est_leaf = {}
    true_area = {int(l["id"]): float(l["area_m2"]) for l in truth["leaves"]}
    for k, v in result.data["estimators"].items():
        per = {int(l["id"]): l["area_m2"] for l in v["leaves"]}
        errs = [
            abs(per[m["pred"]] - true_area[m["true"]]) / true_area[m["true"]]
            for m in cmp["matches"]
            if m["pred"] in per
        ]
        est_leaf[k] = float(np.median(errs)) if errs else float("nan")
    return {
        "layout": layout,
        "seed": seed,
        "seconds": seconds,
        "n_points": len(result.cloud),
        "total_true": truth["total_leaf_area_m2"],
        "total_est": result.leaf_area_m2,
        "lai_true": truth["lai_ratio"],
        "lai_est": result.lai,
        "plants": plants,
        "projected_true": truth["projected_leaf_area_m2"],
        "projected_est": result.data.get("projected_leaf_area_m2"),
        "estimators": estimators,
        "estimator_leaf_median": est_leaf,
        "s_true": 1.0 / s_true,
        "s_est": result.data["scale_m_per_unit"],
        **{k: v for k, v in cmp.items() if k != "matches"},
        "matches": cmp["matches"],
    }


#: Typical maize height by growth stage (m): the real clouds come without units, so each is
#: scaled to the typical height of its stage (from its file name) — an assumption, stated.
STAGE_HEIGHT_M = {"v6": 0.5, "v9": 0.9, "v13": 1.5, "r2": 2.2}


def run_real(path: str) -> dict[str, Any]:
    import re

    import laiflow
    from laiflow.evaluate import match_instances

    cloud = laiflow.read(path)
    label = np.asarray(cloud.fields["label"]).astype(int)
    stage = re.search(r"-(v\d+|r\d+)-", Path(path).name)
    height = STAGE_HEIGHT_M.get(stage.group(1) if stage else "", 1.0)
    result = laiflow.run(cloud, "paper", up="z", plant_height=height, progress=False)
    # The pot (or soil disc) these greenhouse plants stand in is labelled like an organ: a label
    # whose median height is below the stem's lowest point is not a leaf (one per file here).
    z = cloud.points[:, 2]
    foot = z[label == 1].min() if (label == 1).any() else -np.inf
    pot = [int(t) for t in np.unique(label[label >= 2]) if np.median(z[label == t]) < foot]
    true_leaf = np.where((label >= 2) & ~np.isin(label, pot), label, -1)
    m = match_instances(result.cloud.leaf_id, true_leaf, threshold=0.5, min_points=50)
    pot_rows = np.isin(label, pot)
    return {
        "file": Path(path).name,
        "n_points": len(cloud),
        "true": m.n_true,
        "pred": m.n_pred,
        "recall": m.recall,
        "precision": m.precision,
        "pot_labels": pot,
        "pot_as_leaf": float((np.asarray(result.cloud.leaf_id)[pot_rows] >= 0).mean()) if pot_rows.any() else 0.0,
    }


def pct(x: float | None) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flow", default="paper")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="seeds first-seed .. first-seed + seeds - 1 (e.g. 5 for the next five, beside the default page)",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--experiments", nargs="*", default=EXPERIMENTS)
    ap.add_argument("--out", default=str(REPO / "docs" / "accuracy.md"))
    ap.add_argument("--no-real", action="store_true")
    a = ap.parse_args(argv)
    if a.seeds < 1 or a.first_seed < 0:
        ap.error(f"--seeds must be at least 1 and --first-seed at least 0, got {a.seeds} and {a.first_seed}")
    jobs = [(e, s, a.flow) for e in a.experiments for s in range(a.first_seed, a.first_seed + a.seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(run_scene, jobs))
        real = []
        if not a.no_real and LABEL3D.is_dir():
            files = sorted(str(p) for p in (LABEL3D / "multiview").glob("*.txt"))
            real = list(ex.map(run_real, files))
    wall = time.perf_counter() - t0
    out = Path(a.out)
    previous = out.read_text() if out.exists() else ""
    if a.flow == "paper":
        out.with_suffix(".json").write_text(json.dumps({"rows": rows, "real": real}, indent=1, default=float))
        text = render(rows, real, a, wall)
        # Keep the estimator comparison of an earlier `--flow compare-area` run.
        text = _splice(text, _section(previous) or f"{BEGIN}\n{END}\n")
    else:
        # Any other flow fills (only) the estimator section of the existing page.
        out.with_name(f"accuracy-{a.flow}.json").write_text(json.dumps({"rows": rows}, indent=1, default=float))
        section = f"{BEGIN}\n" + render_estimators(rows, a, wall) + f"{END}\n"
        text = _splice(previous, section) if previous else section
    out.write_text(text)
    print(text)
    return 0


BEGIN, END = "<!-- estimators:begin -->", "<!-- estimators:end -->"


def _section(text: str) -> str:
    if BEGIN in text and END in text:
        return text[text.index(BEGIN) : text.index(END) + len(END)] + "\n"
    return ""


def _splice(text: str, section: str) -> str:
    if BEGIN in text and END in text:
        return text[: text.index(BEGIN)] + section + text[text.index(END) + len(END) :].lstrip("\n")
    return text.rstrip("\n") + "\n\n" + section


def render_estimators(rows: list[dict], a: argparse.Namespace, wall: float) -> str:
    """The side-by-side table: every area estimator of the flow on the same leaves."""
    ests = sorted({k for r in rows for k in r["estimators"]})
    L = [
        "## Estimators side by side (same leaves)",
        "",
        f"Measured by `python benchmarks/accuracy.py --flow {a.flow} --seeds {a.seeds}` ({len(rows)} scenes, {wall:.0f} s): "
        "every area estimator of the flow on the leaves that segmentation found, against the exact truth. "
        "Cells: mean total-area error / mean over scenes of the median per-leaf error (matched leaves).",
        "",
        "| experiment | " + " | ".join(ests) + " |",
        "|---|" + "---|" * len(ests),
    ]
    for e in sorted({r["layout"] for r in rows}):
        rs = [r for r in rows if r["layout"] == e]
        cells = []
        for k in ests:
            te = np.mean(
                [abs(r["estimators"][k] - r["total_true"]) / r["total_true"] for r in rs if k in r["estimators"]]
            )
            le = np.nanmean([r["estimator_leaf_median"].get(k, np.nan) for r in rs])
            cells.append(f"{pct(te)} / {pct(le)}")
        L.append(f"| {e} | " + " | ".join(cells) + " |")
    signed = {
        k: np.mean([(r["estimators"][k] - r["total_true"]) / r["total_true"] for r in rows if k in r["estimators"]])
        for k in ests
    }
    per_exp = {
        k: [
            np.mean(
                [
                    (r["estimators"][k] - r["total_true"]) / r["total_true"]
                    for r in rows
                    if r["layout"] == e and k in r["estimators"]
                ]
            )
            for e in sorted({r["layout"] for r in rows})
        ]
        for k in ests
    }
    allo = per_exp.get("allometric") or [np.nan]
    allo_range = f"{100 * np.nanmin(allo):+.0f} to {100 * np.nanmax(allo):+.0f} % per experiment, signed"
    L += [
        "",
        "Mean signed total error: " + ", ".join(f"{k} {100 * v:+.1f} %" for k, v in signed.items()) + ".",
        "",
        "Reading the table (why the estimators differ):",
        "",
        "- `som` and `flattened` share the leaf frame and the outline with its margin-blur correction; they agree "
        "within a few % per leaf. Both lose what segmentation loses: in dense scenes (exp5, exp6) leaves that cross "
        "are split into pieces or merged, and their totals come out low (see the per-experiment table above).",
        "- `allometric` (L × W × 0.75, the paper's manual formula) is only as good as the measured length and width: "
        "the exact blades of these scenes have area / (L × W) ≈ 0.72, so the formula alone is ~+4 %, but the width "
        f"measured on a noisy, partly merged leaf is often too large, and it over-estimates ({allo_range}). It is the number "
        "agronomists know, not an accurate estimator on reconstructed leaves.",
        "- `poisson` (plugin laiflow-poisson: screened Poisson, trimmed to a one-sided sheet) is within a few % on "
        "clean analytic leaves (plugins/laiflow-poisson/README.md) but over-estimates these multi-view-stereo-like "
        "leaves: depth noise along the viewing rays makes them thick and rough, and the trimmed mesh keeps that "
        "roughness and a rim past the margins. It is also far slower than the SOM (measured once on exp1 seed 0: "
        "6.3 s against 0.7 s; stage seconds of every run are in each result.json).",
        "",
    ]
    return "\n".join(L) + "\n"


def _error_budget(rows: list[dict]) -> list[str]:
    """Signed errors per experiment, split into what the scale, the segmentation and the estimator contribute."""
    L = [
        "## Where the error comes from (signed, mean over seeds)",
        "",
        "Total leaf area against the truth as measured; the same at the true scale (the scene's own, instead of "
        "Eq. 8's: areas scale with s²); the leaves matched with IoU ≥ 0.8 only (est / truth of those leaves, at the "
        "true scale: what the area estimator does on well-segmented leaves); the truth area of leaves no prediction "
        "matched (IoU < 0.5); the projected area A_PGL and the LAI ratio.",
        "",
        "| experiment | total | total at true scale | leaves matched at IoU ≥ 0.8 | truth share unmatched | projected area | LAI |",
        "|---|---|---|---|---|---|---|",
    ]

    def spct(v: float) -> str:
        return f"{100 * v:+.1f} %"

    for e in sorted({r["layout"] for r in rows}):
        rs = [r for r in rows if r["layout"] == e]
        tot, at_true, good, unmatched, proj, lai = [], [], [], [], [], []
        for r in rs:
            k2 = (r["s_true"] / r["s_est"]) ** 2
            tot.append(r["total_est"] / r["total_true"] - 1)
            at_true.append(r["total_est"] * k2 / r["total_true"] - 1)
            ok = [m for m in r["matches"] if m["iou"] >= 0.8]
            if ok:
                good.append(sum(m["area_m2"] for m in ok) * k2 / sum(m["true_area_m2"] for m in ok) - 1)
            unmatched.append(1 - sum(m["true_area_m2"] for m in r["matches"]) / r["total_true"])
            pe, pt = r.get("projected_est"), r.get("projected_true")
            proj.append(pe / pt - 1 if pe and pt else np.nan)
            lai.append(r["lai_est"] / r["lai_true"] - 1 if r["lai_est"] and r["lai_true"] else np.nan)
        L.append(
            f"| {e} | {spct(np.mean(tot))} | {spct(np.mean(at_true))} | {spct(np.mean(good)) if good else '–'} | "
            f"{100 * max(0.0, float(np.mean(unmatched))):.1f} % | {spct(np.nanmean(proj)) if np.isfinite(np.nanmean(proj)) else '–'} | "
            f"{spct(np.nanmean(lai))} |"
        )
    L += [
        "",
        "Reading it: the scale moves the total by twice its own error (Eq. 8 from the tallest plant's height, "
        "measured from the soil at its stem foot); leaves segmented well are measured within a few per cent; in "
        "dense scenes the truth share no prediction matched (leaves crossing others, split or merged) is the "
        "largest loss. On single plants every leaf is matched, and what remains is the truth's leaf points the "
        "flow labels stem: leaf bases inside the stem cylinder, where stem and leaf-base points lie at the same "
        "distance from the axis (0.5-1 % of each leaf's points on exp1 seeds 2-4), and the lowest part of the top "
        "leaves' bases (before the stem-top trim of segment.skf the trunk climbed 25-60 mm up the top leaf, 5-12 % "
        "of its points; on exp1 seed 13 it still climbs 80 mm up the upright top leaf, which loses a quarter of its "
        "points and area). Each scene's total carries about 1.5 % (rms) from the scale alone: the height is read "
        "from the soil at the stem foot, and over 120 scenes (exp1-6 x seeds 0-19) that soil level is off by 5.7 mm "
        "rms (the soil's relief under the stem, hidden by the plant; a stem standing in a 2 cm dip, exp1 seed 12, "
        "moves the scale by 2.7 %), while the top reads 1.8 mm high (depth noise lifts the highest point). Medians "
        "over other radii, local plane and quadric fits, soil away from the plant's points and the lowest points "
        "around the stem were measured on those scenes: none brought the height's rms error (0.77 %) down. "
        "With the area estimator alone on the truth's own leaf "
        "labels the total is within 0-2 % (area-weighted over seeds 0-2: exp1 -0.1 %, exp2 +2.0 %, exp6 +1.4 %). The LAI ratio is "
        "low by more than the area because the projected area comes out high: the lattice is smoother than the "
        "truth's wavy margins (measured on the truth-labelled leaves of exp2 seed 2: the projection's error is "
        "2-4 % above the area's; the gap vanishes without the 3 mm margin waves, the V-fold alone gives none).",
    ]
    return L + [""]


def render(rows: list[dict], real: list[dict], a: argparse.Namespace, wall: float) -> str:
    cmd = f"python benchmarks/accuracy.py --flow {a.flow} --seeds {a.seeds}"
    if a.first_seed:
        cmd += f" --first-seed {a.first_seed}"
    if a.no_real:
        cmd += " --no-real"
    if Path(a.out).resolve() != (REPO / "docs" / "accuracy.md").resolve():
        cmd += f" --out {os.path.relpath(a.out, REPO) if Path(a.out).is_absolute() else a.out}"
    seeds = f"seeds {a.first_seed}–{a.first_seed + a.seeds - 1}"
    L = [
        "# Accuracy" + (f" on {seeds}" if a.first_seed else ""),
        "",
        f"Measured by `{cmd}` on {platform.node() or 'this machine'} ({os.cpu_count()} cores, Python {platform.python_version()}), "
        f"{time.strftime('%Y-%m-%d')}, {len(rows)} scenes ({seeds}) in {wall:.0f} s. Raw numbers: `{Path(a.out).with_suffix('.json').name}`.",
        "",
        (
            "The same measured on the next five seeds (5–9) is `accuracy-heldout.md` "
            "(`python benchmarks/accuracy.py --seeds 5 --first-seed 5 --no-real --out docs/accuracy-heldout.md`), "
            "and on seeds 10–14 `accuracy-seeds10-14.md` (`--first-seed 10`). Five seeds move an experiment's mean "
            "total error by about a per cent: read the pages together, and the mean over all fifteen seeds in "
            "`accuracy-pooled.md` (`python benchmarks/accuracy_pooled.py`), which also shows each set's mean."
            if not a.first_seed
            else "The default page (`accuracy.md`) measures seeds 0–4; this one the next seeds, to show how the numbers hold on scenes beyond them."
        ),
        "",
        "Scenes: `laiflow.synth.make_scene(layout=expN, seed=s)`: maize plants at V5–V10 seen by virtual cameras "
        "on rings around them (ray-cast visibility, so hidden leaf parts are missing), depth noise along the rays, "
        "textureless holes, mismatched points and floaters, rough soil, a random tilt, rotation and SfM-style scale. "
        "The flow gets the tallest plant's real height (`--plant-height`, Eq. 8) and nothing else. "
        "Truth areas are of whole leaves, including parts no camera saw.",
        "",
        f"Targets: {targets_text()}.",
        "",
        "## Per experiment (mean over seeds; worst seed in brackets)",
        "",
        "| experiment | scenes | points | total area error | paper's error | median leaf error | leaf recall | leaf precision | plants exact | LAI error | scale error |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in sorted({r["layout"] for r in rows}):
        rs = [r for r in rows if r["layout"] == e]

        def agg(key: str, worst=max) -> str:
            v = np.array([r[key] for r in rs], float)
            return f"{pct(np.nanmean(v))} ({pct(worst(v))})"

        exact = sum(r["n_plants"] == r["n_plants_true"] for r in rs)
        L.append(
            f"| {e} | {len(rs)} | {int(np.mean([r['n_points'] for r in rs]))} | {agg('total_area_error')} | {PAPER_ERROR.get(e, float('nan')):.2f} % | "
            f"{agg('median_leaf_error')} | {agg('leaf_recall', min)} | {agg('leaf_precision', min)} | {exact}/{len(rs)} | {agg('lai_error')} | {agg('scale_error')} |"
        )
    allr = rows
    L += [
        "",
        f"Over all {len(allr)} scenes: total area error mean {pct(np.mean([r['total_area_error'] for r in allr]))}, "
        f"median per-leaf error {pct(np.nanmedian([m['error'] for r in allr for m in r['matches']]))} over "
        f"{sum(len(r['matches']) for r in allr)} matched leaves, recall {pct(np.mean([r['leaf_recall'] for r in allr]))}, "
        f"precision {pct(np.mean([r['leaf_precision'] for r in allr]))}, mean run time {np.mean([r['seconds'] for r in allr]):.1f} s per scene.",
        "",
    ]
    L += _error_budget(rows)
    # Table I shape, the first seed.
    f0 = a.first_seed
    L += [
        f"## Table I shape (seed {f0}): leaf area per plant, m²",
        "",
        "| plant | " + " | ".join(sorted({r["layout"] for r in rows})) + " |",
        "|---|" + "---|" * len({r["layout"] for r in rows}),
    ]
    s0 = {r["layout"]: r for r in rows if r["seed"] == f0}
    nmax = max((len(r["plants"]) for r in s0.values()), default=0)
    for i in range(nmax):
        cells = []
        for e in sorted(s0):
            ps = s0[e]["plants"]
            if i < len(ps):
                p = ps[i]
                est = p["est_area_m2"]
                cells.append(
                    f"{est:.4f} / {p['true_area_m2']:.4f}" if est is not None else f"– / {p['true_area_m2']:.4f}"
                )
            else:
                cells.append("")
        L.append(f"| {chr(97 + i)} (est / truth) | " + " | ".join(cells) + " |")
    L.append("| T (est) | " + " | ".join(f"{s0[e]['total_est'] or 0:.4f}" for e in sorted(s0)) + " |")
    L.append("| GT | " + " | ".join(f"{s0[e]['total_true']:.4f}" for e in sorted(s0)) + " |")
    L.append("| error | " + " | ".join(pct(s0[e]["total_area_error"]) for e in sorted(s0)) + " |")
    L.append(
        "| LAI (est / truth) | "
        + " | ".join(f"{s0[e]['lai_est'] or float('nan'):.3f} / {s0[e]['lai_true']:.3f}" for e in sorted(s0))
        + " |"
    )
    # Table II shape.
    if "exp6" in s0:
        ms = s0["exp6"]["matches"][:10]
        L += [
            "",
            f"## Table II shape (exp6, seed {f0}, first 10 matched leaves): area, m²",
            "",
            "| leaf | " + " | ".join(str(i + 1) for i in range(len(ms))) + " |",
            "|---|" + "---|" * len(ms),
            "| area | " + " | ".join(f"{m['area_m2']:.4f}" for m in ms) + " |",
            "| GT | " + " | ".join(f"{m['true_area_m2']:.4f}" for m in ms) + " |",
            "| error | " + " | ".join(pct(m["error"]) for m in ms) + " |",
        ]
    if real:
        L += [
            "",
            "## Real multi-view maize clouds (Label3DMaize, manual organ labels)",
            "",
            "The `paper` flow with `--up z` and `--plant-height` set to a typical height of the file's growth stage "
            f"({', '.join(f'{k} {v} m' for k, v in STAGE_HEIGHT_M.items())}; the files have no units), "
            "no soil in most files (the ground stage falls back to the lowest points); "
            "a predicted leaf matches a labelled organ (label ≥ 2) at IoU ≥ 0.5; organs under 50 points are not counted. "
            "Every file holds the plant's pot, labelled like an organ: the label whose median height is below the "
            "stem's lowest point is the pot, not a leaf (the last column: the share of its points the flow put in "
            "leaves; `plants.stems` gives pieces below the lowest stem foot to the ground).",
            "",
            "| file | points | labelled leaves | predicted | recall | precision | pot points in leaves |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in real:
            L.append(
                f"| {r['file']} | {r['n_points']} | {r['true']} | {r['pred']} | {pct(r['recall'])} | {pct(r['precision'])} "
                f"| {pct(r.get('pot_as_leaf'))} |"
            )
        L.append(
            f"| mean | | | | {pct(np.nanmean([r['recall'] for r in real]))} | {pct(np.nanmean([r['precision'] for r in real]))} "
            f"| {pct(np.nanmean([r.get('pot_as_leaf', np.nan) for r in real]))} |"
        )
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
