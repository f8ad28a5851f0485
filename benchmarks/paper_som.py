"""The paper's SOM (``area.som``) on truth-labelled leaves: each correction's effect, per experiment.

    python benchmarks/paper_som.py [--variants plain border ...] [--seed 0]

Runs the ``measure`` flow with ``area.som`` (and the given switches) in place of its area stage on
``make_scene(layout="exp1".."exp6", seed)`` with the true labels and the true scale, so the error
is the estimator's alone; prints the total leaf-area error and the median |per-leaf error| as a
markdown table (docs/method.md, Leaf area, The paper's SOM) and the area stage's wall time per leaf.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import numpy as np
import yaml

import laiflow
from laiflow.flow.spec import builtin_flows
from laiflow.synth import make_scene

#: Every variant names its switches (``area.som``'s ``border`` is on by default since 2.1).
VARIANTS: dict[str, dict[str, Any]] = {
    "plain": {"border": False},
    "unfold": {"border": False, "unfold": True},
    "border": {"border": True},
    "border+unfold": {"border": True, "unfold": True},
    "online": {"mode": "online", "border": False},
    "online+border": {"mode": "online", "border": True},
    "search=walk": {"search": "walk", "border": False},
    "search=walk+border": {"search": "walk", "border": True},
}


def measure_flow(params: dict[str, Any]) -> dict[str, Any]:
    """The built-in ``measure`` flow with ``area.som`` (``params``) as its area stage."""
    doc = yaml.safe_load(builtin_flows()["measure"].read_text(encoding="utf-8"))
    doc["name"] = "measure-paper-som"
    doc["stages"] = [
        {"type": "area.som", "id": "som", **params} if s["type"].startswith("area.") else s for s in doc["stages"]
    ]
    return doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    scenes = []
    for k in range(1, 7):
        s = make_scene(layout=f"exp{k}", seed=a.seed)
        lab = s.labels
        fields = {"leaf_id": lab["leaf_id"], "plant_id": lab["plant_id"], "class": lab["cls"].astype(np.uint8)}
        scenes.append((replace(s.cloud, fields={**s.cloud.fields, **fields}), s.truth))
    print("| `area.som` | " + " | ".join(f"exp{k}" for k in range(1, 7)) + " | ms per leaf |")
    print("|---|" + "---|" * 7)
    for name in a.variants:
        cells, ms = [], []
        for cloud, truth in scenes:
            r = laiflow.run(
                cloud,
                measure_flow(VARIANTS[name]),
                scale=1 / truth["scale_units_per_m"],
                progress=False,
                overrides=["ground.given_labels.column=class"],
            )
            true = {l["id"]: l["area_m2"] for l in truth["leaves"]}
            err = [l["area_m2"] / true[l["id"]] - 1 for l in r.data["leaves"] if l["id"] in true]
            total = r.data["leaf_area_m2"] / truth["total_leaf_area_m2"] - 1
            cells.append(f"{100 * total:+.1f} ({100 * np.median(np.abs(err)):.1f})")
            ms.append(1000 * r.data["timings_s"]["som"] / max(len(r.data["leaves"]), 1))
        print(f"| {name} | " + " | ".join(cells) + f" | {np.median(ms):.0f} |", flush=True)


if __name__ == "__main__":
    main()
