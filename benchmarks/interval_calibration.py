"""Calibrate the leaf-area interval's two constants (laiflow.geometry.area.interval) on the tune family.

1. ``SPLIT_HALF_SCALE``, with perfect labels (``--perfect``): the ``measure`` flow on the truth's
   leaf labels; every leaf's error at the true scale against its split-half interval, whose
   half-width scales linearly with the constant, so one run gives the coverage at every scale.
2. ``CONTACT_SCALE``, in the full flow (the default): every scene through ``laiflow.run`` as a
   user would (the file and the tallest plant's true height), the predicted leaves matched to the
   truth at IoU >= 0.5; for each matched leaf its error, its split-half half-width (contact term
   off) and its contact share; the coverage with the contact term added at a grid of scales.

Choose on ``tune`` only; other families are for reporting.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/interval_calibration.py tune --perfect
    PYTHONPATH=$PWD .venv/bin/python benchmarks/interval_calibration.py tune
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from scipy.stats import norm, spearmanr

import laiflow
from laiflow.evaluate import compare_with_truth
from laiflow.flow.spec import load_flow
from laiflow.geometry.area.interval import SPLIT_HALF_SCALE
from laiflow.stages.uncertainty import leaf_contact_shares
from laiflow.synth import load_truth, write_scene
from laiflow.synth.families import family_scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy import measure_given_labels, true_scale_factor  # a sibling script

#: The grids of scales tried.
SPLIT_HALF_SCALES = (0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4)
CONTACT_SCALES = (0.0, 2.0, 4.0, 5.0, 5.5, 6.0, 8.0)


def _scenes(family: str) -> Iterator[tuple[str, str, dict, dict]]:
    """Each scene of ``family`` written to a temporary file: its name, path, truth and labels."""
    for spec in family_scenes(family):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "scene.ply")
            write_scene(spec.make(), path)
            truth, labels = load_truth(path)
            yield spec.name, path, truth, labels


def leaves_of(family: str) -> list[dict]:
    """Matched leaves of every scene of ``family``: error, interval half-width without contact, contact share."""
    flow = load_flow("laiflow", overrides=["uncertainty.split_half.contact_scale=0"])
    rows = []
    for name, path, truth, labels in _scenes(family):
        r = laiflow.run(path, flow, plant_height=float(truth["tallest_plant_height_m"]), progress=False)
        cmp = compare_with_truth(r, truth, labels)
        k2 = true_scale_factor(truth, r.data)
        share = leaf_contact_shares(r.flow_data)
        leaves = {int(lf["id"]): lf for lf in r.data["leaves"]}
        for m in cmp["matches"]:
            lf = leaves.get(int(m["pred"]))
            if not m["true_area_m2"] or not lf or not lf["area_m2"] or lf.get("area_hi_m2") is None:
                continue
            a = float(lf["area_m2"])
            rows.append(
                {
                    "scene": name,
                    "err": abs(a * k2 / float(m["true_area_m2"]) - 1.0),
                    "half": (float(lf["area_hi_m2"]) - a) / a,
                    "q": share.get(int(m["pred"]), 0.0),
                }
            )
        print(f"{name}: {len(rows)} matched leaves so far", flush=True)
    return rows


def perfect_leaves_of(family: str) -> list[dict]:
    """Every truth leaf of ``family`` measured from its own labels: error and interval half-width."""
    rows = []
    for name, path, truth, labels in _scenes(family):
        r = measure_given_labels(path, truth, labels)
        k2 = true_scale_factor(truth, r.data)
        true_area = {int(lf["id"]): float(lf["area_m2"]) for lf in truth["leaves"]}
        for lf in r.data["leaves"]:
            t, a = true_area.get(int(lf["id"])), lf["area_m2"]
            if not t or not a or lf.get("area_hi_m2") is None:
                continue
            rows.append({"scene": name, "err": abs(a * k2 / t - 1.0), "half": (lf["area_hi_m2"] - a) / a})
        print(f"{name}: {len(rows)} leaves so far", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("families", nargs="+")
    ap.add_argument(
        "--scales", type=float, nargs="+", default=None, help="scales to try (default: the grid of the mode run)"
    )
    ap.add_argument("--level", type=float, default=0.8)
    ap.add_argument("--perfect", action="store_true", help="calibrate SPLIT_HALF_SCALE with perfect labels")
    args = ap.parse_args()
    z = float(norm.ppf(0.5 * (1 + args.level)))
    if args.perfect:
        for fam in args.families:
            rows = perfect_leaves_of(fam)
            e = np.array([r["err"] for r in rows])
            unit = np.array([r["half"] for r in rows]) / SPLIT_HALF_SCALE  # half-width per unit of the scale
            print(f"{fam}: {len(rows)} leaves (perfect labels), intervals at SPLIT_HALF_SCALE {SPLIT_HALF_SCALE:g}")
            for sc in args.scales or SPLIT_HALF_SCALES:
                print(f"  split-half scale {sc:g}: coverage {100 * float(np.mean(e <= sc * unit)):.1f} %")
        return
    for fam in args.families:
        rows = leaves_of(fam)
        e = np.array([r["err"] for r in rows])
        sig = np.array([r["half"] for r in rows]) / z
        q = np.array([r["q"] for r in rows])
        print(f"{fam}: {len(rows)} matched leaves; Spearman |error| vs contact share {spearmanr(e, q)[0]:.2f}")
        for c in args.scales or CONTACT_SCALES:
            cov = float(np.mean(e <= z * np.hypot(sig, c * q)))
            print(f"  contact scale {c:g}: coverage {100 * cov:.1f} % (nominal {100 * args.level:.0f} %)")


if __name__ == "__main__":
    main()
