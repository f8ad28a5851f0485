"""Leaf-instance recall, precision and matched IoU on the real Label3DMaize clouds, through the user's path.

Usage::

    .venv/bin/python benchmarks/segmentation_real.py [--data DIR] [--set multiview|handheld|all]
        [--out docs/segmentation.md]

Each file (``x y z label``; label 1 stem, 2..N organs) is run as a user runs it:
``laiflow.run(path, plant_height=...)`` with the default flow, and nothing else. The
data's README does not say that z is up (the multiview stems lie along "±z", the handheld
clouds' up "is not always z"), so no ``--up`` is passed: the flow finds up itself (the soil's
normal, or its estimate from the cloud, ``result.json``'s ``up``), and how far the up it used
(``ground_plane.normal``) is from the truth's stem axis (the principal axis of label 1,
oriented towards the other organs) is reported in degrees, with how up was obtained
(``up.source``). ``--up-from-truth`` passes that truth axis as ``--up`` instead (what a user
who knows the up axis passes). The files have no units and no plant height, so a first run gets none;
when the flow then fails or warns that the scale is implausible (as it tells the user), the
run is repeated with the typical height of the growth stage in the file name
(:data:`TYPICAL_HEIGHT_M`), what a user who knows the stage would pass as ``--plant-height``.

A predicted leaf (``leaf_id`` of the result's cloud) matches a labelled organ (label >= 2) at
IoU >= 0.5 (:func:`laiflow.evaluate.match_instances`); organs under 50 points are not counted.
Every multiview file holds its pot or soil disc inside one organ label (its last): the label
most of whose points (more than :data:`POT_SHARE_BELOW`) lie below the lowest stem point is that
pot, not a leaf. Its points count as no leaf (the flow should give them to the ground, issue 28),
so a predicted leaf made of them is a false leaf; ``pot in leaves`` is the share of its points
the flow left in leaves; ``plants`` the plants the flow found (every file holds one).
``--pot-as-organ`` counts the pot like any organ (the figures before session 19). The
Label3DMaize data are GPL-3.0: they are read in place, never copied; without them the script
says so and exits 0.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
import time
from pathlib import Path

import numpy as np

import laiflow
from laiflow.errors import LaiflowError
from laiflow.evaluate import match_instances

_REPO = Path(__file__).resolve().parents[1]
#: ``../shared/data/label3dmaize`` beside the checkout (or beside the folder holding a git worktree).
DEFAULT_DATA = next(
    (
        p / "shared" / "data" / "label3dmaize"
        for p in _REPO.parents
        if (p / "shared" / "data" / "label3dmaize").is_dir()
    ),
    _REPO.parent / "shared" / "data" / "label3dmaize",
)
#: Typical height of maize at the growth stage of a file name, metres (a user's guess from the
#: stage, not a measurement; the same as docs/accuracy.md's Label3DMaize table).
TYPICAL_HEIGHT_M = {"v3": 0.25, "v6": 0.5, "v9": 0.9, "v12": 1.3, "v13": 1.5, "r2": 2.2}
MIN_ORGAN_POINTS = 50
#: An organ label is the pot or soil disc when more than this share of its points lies below the
#: stem label's lowest point (a fact about the data, not a method constant: on the 12 multiview
#: files the pots hold 0.72-1.00 of their points there, the leaves at most 0.50; no handheld
#: label passes 0.01).
POT_SHARE_BELOW = 0.6


def truth_axis(points: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The stem label's principal axis, oriented towards the other organs."""
    stem = points[labels == 1]
    c = stem.mean(axis=0)
    v = np.linalg.svd(stem - c, full_matrices=False)[2][0]
    return v if (points[labels >= 2].mean(axis=0) - c) @ v >= 0 else -v


#: What the multi-view set is to the method (printed under its table, and by benchmarks/accuracy.py).
DEVELOPMENT_NOTE = (
    "Development data, not held out: session 19 wrote three rules for failures diagnosed on these multi-view "
    "files (a free leaf leaving the stem, on nk-v9; a pot below the foot when up is only assumed or estimated, "
    "on the multi-view pots; a pot's rim, on xy-v6; docs/method.md, Pots), so they count with the `tune` family "
    "for those rules, and their figures say what the rules do where they were written. The handheld clouds are "
    "the held-out real data."
)


def pot_labels(points: np.ndarray, labels: np.ndarray, axis: np.ndarray) -> list[int]:
    """Organ labels (>= 2) holding more than :data:`POT_SHARE_BELOW` of their points below the lowest stem point."""
    h = points @ axis
    low = float(h[labels == 1].min())
    return [int(t) for t in np.unique(labels[labels >= 2]) if float(np.mean(h[labels == t] < low)) > POT_SHARE_BELOW]


def stage_of(name: str) -> str | None:
    """Growth stage in a file name (``xy-v6-...``, ``v-6-1-...``), e.g. ``"v6"``."""
    m = re.match(r"^(?:[a-z]+-)?(v|r)-?(\d+)", name)
    return None if m is None else f"{m.group(1)}{m.group(2)}"


def run_file(path: Path, *, up_from_truth: bool = False, pot_as_organ: bool = False) -> dict:
    """Run the default flow on one file as a user would, and score its leaves."""
    raw = np.loadtxt(path)
    pts, lab = raw[:, :3], raw[:, 3].astype(np.int64)
    truth_up = truth_axis(pts, lab)
    up = tuple(float(x) for x in truth_up) if up_from_truth else None
    t0 = time.perf_counter()
    height = None
    try:
        res = laiflow.run(path, up=up, progress=False)
        redo = any(w["code"] == "scale_implausible" for w in res.warnings)
    except LaiflowError:
        res, redo = None, True
    if redo:
        height = TYPICAL_HEIGHT_M.get(stage_of(path.name) or "")
        try:
            res = laiflow.run(path, up=up, plant_height=height, progress=False)
        except LaiflowError as exc:
            return {"file": path.name, "n": len(pts), "error": str(exc).splitlines()[0][:120], "angle": float("nan")}
    assert res is not None
    used = np.asarray(res.data["ground_plane"]["normal"], float)
    angle = float(np.degrees(np.arccos(np.clip(used @ truth_up / np.linalg.norm(used), -1, 1))))
    source = (res.data.get("up") or {}).get("source", "")
    seconds = time.perf_counter() - t0
    pred = np.asarray(res.cloud.leaf_id)
    if len(pred) != len(lab):
        return {"file": path.name, "n": len(pts), "error": f"{len(pred)} result rows for {len(lab)}", "angle": angle}
    pots = [] if pot_as_organ else pot_labels(pts, lab, truth_up)
    pot = np.isin(lab, pots)
    truth = np.where((lab >= 2) & ~pot, lab, -1)
    m = match_instances(pred, truth, threshold=0.5, min_points=MIN_ORGAN_POINTS)
    return {
        "file": path.name,
        "n": len(pts),
        "n_true": m.n_true,
        "n_pred": m.n_pred,
        "matched": len(m.pairs),
        "recall": m.recall,
        "precision": m.precision,
        "iou": float(np.mean([p[2] for p in m.pairs])) if m.pairs else float("nan"),
        "angle": angle,
        "height": height,
        "seconds": seconds,
        "up_source": source,
        "warnings": sorted({w["code"] for w in res.warnings}),
        "pot_in_leaves": float(np.mean(pred[pot] >= 0)) if pot.any() else float("nan"),
        "plants": len(res.flow_data.plants),
    }


def _table(rows: list[dict]) -> list[str]:
    out = [
        "| file | points | organs | predicted | matched | recall | precision | mean IoU | up error (deg) "
        "| up from | --plant-height | s | pot in leaves | plants (1 true) | warnings |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['file']} | {r['n']} | | | | | | | | | | | | | failed: {r['error']} |")
            continue
        h = "" if r["height"] is None else f"{r['height']:g}"
        pot = "" if np.isnan(r["pot_in_leaves"]) else f"{r['pot_in_leaves']:.2f}"
        out.append(
            f"| {r['file']} | {r['n']} | {r['n_true']} | {r['n_pred']} | {r['matched']} | {r['recall']:.2f} "
            f"| {r['precision']:.2f} | {r['iou']:.2f} | {r['angle']:.1f} | {r['up_source']} | {h} | {r['seconds']:.1f} "
            f"| {pot} | {r['plants']} | {', '.join(r['warnings'])} |"
        )
    ok = [r for r in rows if "error" not in r]
    nt, npred, nm = (sum(r[k] for r in ok) for k in ("n_true", "n_pred", "matched"))
    ious = [r["iou"] * r["matched"] for r in ok if r["matched"]]
    out.append(
        f"| **all** | | {nt} | {npred} | {nm} | {nm / max(nt, 1):.3f} | {nm / max(npred, 1):.3f} "
        f"| {sum(ious) / max(nm, 1):.3f} | {np.median([r['angle'] for r in ok]):.1f} (median) | | | "
        f"{sum(r.get('seconds', 0) for r in ok):.0f} | | {sum(r['plants'] == 1 for r in ok)} of {len(ok)} exact | |"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the label3dmaize folder")
    ap.add_argument("--set", choices=["multiview", "handheld", "all"], default="all")
    ap.add_argument("--out", type=Path, default=None, help="write the tables to this Markdown file")
    ap.add_argument(
        "--append", action="store_true", help="add this run's sets (and its command and time) to an existing --out"
    )
    ap.add_argument(
        "--up-from-truth", action="store_true", help="pass the truth's stem axis as --up (default: no --up, as a user)"
    )
    ap.add_argument(
        "--pot-as-organ",
        action="store_true",
        help="count the pot / soil label as an organ (the figures before session 19)",
    )
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(f"no Label3DMaize data at {args.data} (pass --data); nothing measured", file=sys.stderr)
        return 0
    logging.disable(logging.WARNING)  # the flow's warnings land in the table
    sets = {"multiview": ["multiview"], "handheld": ["handheld-scanner"], "all": ["multiview", "handheld-scanner"]}
    t_all = time.perf_counter()
    lines: list[str] = []
    for sub in sets[args.set]:
        rows = []
        for f in sorted((args.data / sub).glob("*.txt")):
            rows.append(run_file(f, up_from_truth=args.up_from_truth, pot_as_organ=args.pot_as_organ))
            print(rows[-1], flush=True)
        note = ["", DEVELOPMENT_NOTE] if sub == "multiview" else []
        lines += ["", f"## {sub}", *note, "", *_table(rows)]
    wall = time.perf_counter() - t_all
    cmd = "PYTHONPATH=$PWD .venv/bin/python benchmarks/segmentation_real.py " + " ".join(argv or sys.argv[1:])
    head = [
        "# Segmentation of real plants through the user's path (Label3DMaize)",
        "",
        "Written by `benchmarks/segmentation_real.py` (its docstring says how each file is run): the default "
        "flow of `laiflow.run` without `--up` (the flow finds up: `up from` is its `result.json` `up.source`), "
        "`--plant-height` only after the flow asked for a scale, then the typical height of the file's growth "
        "stage. Leaves matched at IoU >= 0.5 (`laiflow.evaluate.match_instances`, organs of 50 points or more; "
        "the pot / soil label is no organ unless `--pot-as-organ`, `pot in leaves` its share left in leaves); "
        "mean IoU over the matched pairs; up error: angle between the up the flow used and the truth's stem axis.",
        "",
        f"Command: `{cmd.strip()}`; wall time {wall:.0f} s (2 shared cores).",
    ]
    if args.append and args.out is not None and args.out.is_file():
        text = args.out.read_text(encoding="utf-8") + "\n".join(["", head[-1], *lines]) + "\n"
    else:
        text = "\n".join(head + lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
