"""Calibrate ``CONTACT_SCALE`` (laiflow.geometry.area.interval) on the tune family, in the full flow.

Runs every scene of the given families through ``laiflow.run`` as a user would (the file and
the tallest plant's true height), matches the predicted leaves to the truth at IoU >= 0.5, and
for each matched leaf keeps its error at the true scale, its split-half interval half-width and
its contact share. Then prints the coverage of the nominal interval when the contact term is
added with a grid of scales. Choose on ``tune`` only; other families are for reporting.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/contact_interval.py tune
"""

from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np
from scipy.stats import norm, spearmanr

import laiflow
from laiflow.cloud import PointClass
from laiflow.evaluate import compare_with_truth
from laiflow.flow.spec import load_flow
from laiflow.geometry.area.interval import contact_shares
from laiflow.synth import load_truth, write_scene
from laiflow.synth.families import family_scenes


def leaves_of(family: str) -> list[dict]:
    """Matched leaves of every scene of ``family``: error, interval half-width without contact, contact share."""
    flow = load_flow("laiflow", overrides=["uncertainty.split_half.contact_scale=0"])
    rows = []
    for spec in family_scenes(family):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "scene.ply")
            write_scene(spec.make(), path)
            truth, labels = load_truth(path)
            r = laiflow.run(path, flow, plant_height=float(truth["tallest_plant_height_m"]), progress=False)
            cmp = compare_with_truth(r, truth, labels)
        s = float(r.data["scale_m_per_unit"])
        k2 = (1.0 / float(truth["scale_units_per_m"]) / s) ** 2
        c = r.cloud
        on = (c.cls == PointClass.LEAF) | (c.cls == PointClass.STEM)
        lab = np.where(c.cls[on] == PointClass.LEAF, c.leaf_id[on], -1)
        share = contact_shares(c.points[on] * s, lab, touch=3.0 * float(r.data["point_spacing_m"]))
        leaves = {int(lf["id"]): lf for lf in r.data["leaves"]}
        for m in cmp["matches"]:
            lf = leaves.get(int(m["pred"]))
            if not m["true_area_m2"] or not lf or not lf["area_m2"] or lf.get("area_hi_m2") is None:
                continue
            a = float(lf["area_m2"])
            rows.append(
                {
                    "scene": spec.name,
                    "err": abs(a * k2 / float(m["true_area_m2"]) - 1.0),
                    "half": (float(lf["area_hi_m2"]) - a) / a,
                    "q": share.get(int(m["pred"]), 0.0),
                }
            )
        print(f"{spec.name}: {len(rows)} matched leaves so far", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("families", nargs="+")
    ap.add_argument("--scales", type=float, nargs="+", default=[0, 2, 4, 5, 5.5, 6, 8])
    ap.add_argument("--level", type=float, default=0.8)
    args = ap.parse_args()
    z = float(norm.ppf(0.5 * (1 + args.level)))
    for fam in args.families:
        rows = leaves_of(fam)
        e = np.array([r["err"] for r in rows])
        sig = np.array([r["half"] for r in rows]) / z
        q = np.array([r["q"] for r in rows])
        print(f"{fam}: {len(rows)} matched leaves; Spearman |error| vs contact share {spearmanr(e, q)[0]:.2f}")
        for c in args.scales:
            cov = float(np.mean(e <= z * np.hypot(sig, c * q)))
            print(f"  contact scale {c:g}: coverage {100 * cov:.1f} % (nominal {100 * args.level:.0f} %)")


if __name__ == "__main__":
    main()
