"""Rolled and cupped blades (issue 27): one generator blade, scanned like ``tune``, measured on its truth label.

Each case is a single blade (:class:`~laiflow.synth.leaf.LeafParams` with ``roll_deg`` /
``roll_spiral`` / ``curl_deg``) standing alone, erect like a whorl leaf, scanned by the default
ring-camera multi-view stereo of :func:`~laiflow.synth.make_scene` (24 cameras at 0.9 and
1.6 m, 2 mm depth noise per metre, 1 % mismatches; no holes, no floaters), its points taken by
their truth label (perfect segmentation), and measured by ``area.leaf_surface``'s geometry
function as the stage calls it. The truth is the unrolled blade's area
(:func:`~laiflow.synth.surfaces.leaf_truth_of`: what a leaf-area meter reads).
Development data: seeds from 7000 (outside every test family's block).

    PYTHONPATH=$PWD .venv/bin/python benchmarks/rolled_leaves.py [--out /tmp/s20/roll-sweep.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from laiflow.cloud import PointClass
from laiflow.synth.leaf import LeafParams
from laiflow.synth.sampling import RayScene, point_labels, sample_views
from laiflow.synth.scene import frame_cameras
from laiflow.synth.surfaces import SurfaceBuilder

#: A whorl leaf of the generator (laiflow.synth.plant._whorl_leaf's shape), before its roll.
WHORL = LeafParams(
    origin=(0.0, 0.0, 0.5),
    length_m=0.3,
    max_width_m=0.3 * 0.075,
    u_max=0.55,
    base_width_frac=0.5,
    theta0_deg=6.0,
    theta_tip_deg=20.0,
    fold_deg=0.0,
    twist_deg=0.0,
    wave_amp_m=0.0,
)


def scan_leaf(lp: LeafParams, seed: int, *, density: float = 1.0) -> tuple[np.ndarray, float]:
    """The blade's labelled points (metres) under the tune family's ring-camera scan, and its true area."""
    build = SurfaceBuilder()
    truth = build.add_leaf(lp, leaf_id=0, plant_id=0, color=[0.18, 0.42, 0.10], tip_color=[0.55, 0.58, 0.22])
    surf = build.build()
    scene = RayScene(surf)
    gen = np.random.default_rng(seed)
    cams, _, _ = frame_cameras(surf, heights_m=(0.9, 1.6), distance_m=1.2, n_cameras=24, density=density, rng=gen)
    hits = sample_views(scene, cams, noise_m=0.002, mismatch=0.01, min_cos=0.1, ground_keep=0.12, rng=gen)
    lab = point_labels(scene, hits["tri"].astype(np.int64), hits["points"], hits["mismatch"].astype(bool))
    keep = (lab["leaf_id"] == 0) & (lab["cls"] == PointClass.LEAF)
    return hits["points"][keep], float(truth["area_m2"])


def measure(points: np.ndarray, **kw: Any) -> dict[str, Any]:
    """``area.leaf_surface``'s area of one labelled leaf (as the stage calls it, seed 0) and its diagnostics."""
    from laiflow.geometry.area.som import leaf_surface_area
    from laiflow.geometry.leaf.outline import fit_once

    fit = fit_once(points, rng=np.random.default_rng(0))
    res = leaf_surface_area(points, fit=fit, **kw)
    d = res.diagnostics
    return {
        "area_m2": res.area_m2,
        "offset_m": d.get("deblur_offset_m"),
        "noise_m": d.get("normal_noise_m"),
        "spacing_m": d.get("spacing_m"),
        "thickness_m": d.get("thickness_m"),
    }


def sweep(rolls: list[float], lengths: list[float], seeds: list[int], spiral: float = 0.25) -> list[dict]:
    rows = []
    for length in lengths:
        for roll in rolls:
            for seed in seeds:
                lp = replace(
                    WHORL,
                    length_m=length,
                    max_width_m=0.075 * length,
                    roll_deg=roll,
                    roll_spiral=spiral if roll > 360 else 0.0,
                    azimuth_deg=float(37 * seed % 360),
                )
                pts, true = scan_leaf(lp, seed)
                row: dict[str, Any] = {"length_m": length, "roll_deg": roll, "seed": seed, "n": len(pts)}
                row["true_m2"] = true
                for tag, kw in (("deblur", {}), ("plain", {"deblur": False})):
                    m = measure(pts, **kw)
                    row[tag] = m
                    row[f"err_{tag}"] = m["area_m2"] / true - 1.0
                rows.append(row)
                print(
                    f"L={length:.2f} roll={roll:5.0f} s={seed} n={len(pts):6d} true={1e4 * true:7.1f} cm2 "
                    f"default {100 * row['err_deblur']:+6.1f} %  no deblur {100 * row['err_plain']:+6.1f} %  "
                    f"offset {1e3 * (row['deblur']['offset_m'] or 0):.2f} mm",
                    flush=True,
                )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rolls", default="0,60,120,180,240,300,360,420,480,560")
    ap.add_argument("--lengths", default="0.15,0.3,0.5")
    ap.add_argument("--seeds", default="7000,7001")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    rows = sweep(
        [float(x) for x in a.rolls.split(",")],
        [float(x) for x in a.lengths.split(",")],
        [int(x) for x in a.seeds.split(",")],
    )
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
