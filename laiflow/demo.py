"""``laiflow demo``: a synthetic 6-plant scene through the default flow, checked against its truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np

__all__ = ["run_demo"]


def run_demo(out: str | Path = "laiflow-out/demo", *, seed: int = 0, flow: str = "laiflow") -> str:
    """Generate the scene, run ``flow`` with the known plant height, write and summarise.

    The known height of the tallest plant plays the part of the ruler the paper's authors
    used (Eq. 8); it comes from the scene's truth file, as it would from a field note.
    """
    from laiflow.api import run
    from laiflow.evaluate import compare_with_truth
    from laiflow.synth import load_truth, make_scene, write_scene

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cloud_path = out / "scene.ply"
    scene = make_scene(layout="exp6", seed=seed)
    write_scene(scene, cloud_path)
    truth, labels = cast("tuple[dict[str, Any], dict[str, np.ndarray]]", load_truth(cloud_path))  # just written
    height = float(truth["tallest_plant_height_m"])
    result = run(cloud_path, flow, plant_height=height)
    result.write(out)
    cmp = compare_with_truth(result, truth, labels)
    lines = [
        f"synthetic scene: {len(result.cloud)} points, {len(truth['plants'])} plants, "
        f"{len(truth['leaves'])} leaves (seed {seed}) -> {cloud_path}",
        f"laiflow run {cloud_path} --flow {flow} --plant-height {height:.4f} --out {out}",
        "",
        result.table(),
        "",
        "against the scene's exact truth:",
        f"  leaf area      {result.leaf_area_m2 or float('nan'):.4f} m2 vs {truth['total_leaf_area_m2']:.4f} m2  "
        f"(error {100 * cmp['total_area_error']:.1f} %)",
        f"  LAI (ratio)    {result.lai or float('nan'):.3f} vs {truth['lai_ratio']:.3f}  "
        f"(error {100 * cmp['lai_error']:.1f} %)",
        f"  leaves found   recall {100 * cmp['leaf_recall']:.0f} %, "
        f"precision {100 * cmp['leaf_precision']:.0f} % (IoU >= 0.5); "
        f"median per-leaf area error {100 * np.nan_to_num(cmp['median_leaf_error'], nan=1):.1f} %",
        f"  plants         {cmp['n_plants']} found, {cmp['n_plants_true']} true",
        "",
        f"outputs in {out}/: result.json, leaves.csv, plants.csv, segmented.ply",
    ]
    return "\n".join(lines)
