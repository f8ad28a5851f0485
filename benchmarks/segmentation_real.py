"""Leaf-instance recall, precision and matched IoU on the real Label3DMaize clouds, through the user's path.

Usage::

    .venv/bin/python benchmarks/segmentation_real.py [--data DIR] [--set multiview|handheld|all]
        [--out docs/segmentation.md]

Each file (``x y z label``; label 1 stem, 2..N organs) is run as a user runs it:
``laiflow.run(path, up=..., plant_height=...)`` with the default flow, and nothing else. The
data's README does not say that z is up (the multiview stems lie along "±z", the handheld
clouds' up "is not always z"), so up is estimated from the cloud alone (:func:`estimate_up`:
the stem column) and passed as a vector, as a user would pass ``--up``; how far that estimate
is from the truth's stem axis (the principal axis of label 1, oriented towards the leaves) is
reported in degrees. The files have no units and no plant height, so a first run gets none;
when the flow then fails or warns that the scale is implausible (as it tells the user), the
run is repeated with the typical height of the growth stage in the file name
(:data:`TYPICAL_HEIGHT_M`), what a user who knows the stage would pass as ``--plant-height``.

A predicted leaf (``leaf_id`` of the result's cloud) matches a labelled organ (label >= 2) at
IoU >= 0.5 (:func:`laiflow.evaluate.match_instances`); organs under 50 points are not counted.
Some multiview files hold the pot or soil disc inside an organ label: it is counted like any
organ. The Label3DMaize data are GPL-3.0: they are read in place, never copied; without them
the script says so and exits 0.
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
from laiflow.geometry.plants.stems import find_stems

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


def estimate_up(points: np.ndarray) -> np.ndarray:
    """Up from the cloud alone: the axis of the longest stem column found along a principal axis.

    Along each of the three principal axes, both ways, stems are searched in the lower half
    (:func:`find_stems`, widths relative to the extent along the axis: a stem at most 0.08 of
    it across, a column at least 0.05 long); the axis of the column rising most is the
    estimate (without any column, the first principal axis), pointing away from the cloud's
    narrower end (the lowest tenth of the extent along it: the stem foot, not the leaves).
    """
    from scipy.spatial import cKDTree

    pts = points - points.mean(axis=0)
    d, _ = cKDTree(pts).query(pts, k=2, workers=-1)
    spacing = float(np.median(d[:, 1]))
    axes = np.linalg.svd(pts, full_matrices=False)[2]
    best, best_rise = None, 0.0
    for a in axes:
        for u in (a, -a):
            h = pts @ u
            span = float(np.ptp(h))
            stems = find_stems(
                pts,
                up=u,
                offset=-float(h.min()),
                spacing=spacing,
                max_diameter=0.08 * span,
                min_length=0.05 * span,
                search_height=0.5 * span,
            )
            for s in stems:
                foot = float(s.foot @ u - h.min())
                rise = s.height - foot
                if rise > best_rise:
                    best, best_rise = np.asarray(s.axis, float), rise
    u = axes[0] if best is None else best
    # A stem stands at the bottom of its plant: the cloud's end where the lowest tenth of its
    # extent is narrower (the stem, a pot's rim at most) is down, the leafy end up.
    h = pts @ u
    span = float(np.ptp(h))
    lo, hi = h <= h.min() + 0.1 * span, h >= h.max() - 0.1 * span
    width = []
    for m in (lo, hi):
        q = pts[m] - np.outer(h[m], u)
        width.append(float(np.linalg.norm(q - q.mean(axis=0), axis=1).mean()))
    return u if width[0] <= width[1] else -u


def truth_axis(points: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The stem label's principal axis, oriented towards the other organs."""
    stem = points[labels == 1]
    c = stem.mean(axis=0)
    v = np.linalg.svd(stem - c, full_matrices=False)[2][0]
    return v if (points[labels >= 2].mean(axis=0) - c) @ v >= 0 else -v


def stage_of(name: str) -> str | None:
    """Growth stage in a file name (``xy-v6-...``, ``v-6-1-...``), e.g. ``"v6"``."""
    m = re.match(r"^(?:[a-z]+-)?(v|r)-?(\d+)", name)
    return None if m is None else f"{m.group(1)}{m.group(2)}"


def run_file(path: Path) -> dict:
    """Run the default flow on one file as a user would, and score its leaves."""
    raw = np.loadtxt(path)
    pts, lab = raw[:, :3], raw[:, 3].astype(np.int64)
    t0 = time.perf_counter()
    up = estimate_up(pts)
    t_up = time.perf_counter() - t0
    angle = float(np.degrees(np.arccos(np.clip(up @ truth_axis(pts, lab), -1, 1))))
    height = None
    try:
        res = laiflow.run(path, up=tuple(float(x) for x in up), progress=False)
        redo = any(w["code"] == "scale_implausible" for w in res.warnings)
    except LaiflowError:
        res, redo = None, True
    if redo:
        height = TYPICAL_HEIGHT_M.get(stage_of(path.name) or "")
        try:
            res = laiflow.run(path, up=tuple(float(x) for x in up), plant_height=height, progress=False)
        except LaiflowError as exc:
            return {"file": path.name, "n": len(pts), "error": str(exc).splitlines()[0][:120], "angle": angle}
    seconds = time.perf_counter() - t0
    assert res is not None
    pred = np.asarray(res.cloud.leaf_id)
    if len(pred) != len(lab):
        return {"file": path.name, "n": len(pts), "error": f"{len(pred)} result rows for {len(lab)}", "angle": angle}
    truth = np.where(lab >= 2, lab, -1)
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
        "up_seconds": t_up,
        "warnings": sorted({w["code"] for w in res.warnings}),
    }


def _table(rows: list[dict]) -> list[str]:
    out = [
        "| file | points | organs | predicted | matched | recall | precision | mean IoU | up error (deg) "
        "| --plant-height | s | warnings |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['file']} | {r['n']} | | | | | | | {r['angle']:.1f} | | | failed: {r['error']} |")
            continue
        h = "" if r["height"] is None else f"{r['height']:g}"
        out.append(
            f"| {r['file']} | {r['n']} | {r['n_true']} | {r['n_pred']} | {r['matched']} | {r['recall']:.2f} "
            f"| {r['precision']:.2f} | {r['iou']:.2f} | {r['angle']:.1f} | {h} | {r['seconds']:.1f} "
            f"| {', '.join(r['warnings'])} |"
        )
    ok = [r for r in rows if "error" not in r]
    nt, npred, nm = (sum(r[k] for r in ok) for k in ("n_true", "n_pred", "matched"))
    ious = [r["iou"] * r["matched"] for r in ok if r["matched"]]
    out.append(
        f"| **all** | | {nt} | {npred} | {nm} | {nm / max(nt, 1):.3f} | {nm / max(npred, 1):.3f} "
        f"| {sum(ious) / max(nm, 1):.3f} | {np.median([r['angle'] for r in rows]):.1f} (median) | | "
        f"{sum(r.get('seconds', 0) for r in ok):.0f} | |"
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
            rows.append(run_file(f))
            print(rows[-1], flush=True)
        lines += ["", f"## {sub}", "", *_table(rows)]
    wall = time.perf_counter() - t_all
    cmd = "PYTHONPATH=$PWD .venv/bin/python benchmarks/segmentation_real.py " + " ".join(argv or sys.argv[1:])
    head = [
        "# Segmentation of real plants through the user's path (Label3DMaize)",
        "",
        "Written by `benchmarks/segmentation_real.py` (its docstring says how each file is run): the default "
        "flow of `laiflow.run`, up estimated from the cloud (the stem column) and passed as `--up` would be, "
        "`--plant-height` only after the flow asked for a scale, then the typical height of the file's growth "
        "stage. Leaves matched at IoU >= 0.5 (`laiflow.evaluate.match_instances`, organs of 50 points or more); "
        "mean IoU over the matched pairs; up error: angle between the estimated up and the truth's stem axis.",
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
