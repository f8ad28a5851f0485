"""The plot's ground area (LAI per ground area) against the truth's planting grid.

    python benchmarks/ground_area.py [--layouts exp2,exp4,exp5,exp6] [--seeds 5] [--grid 3x5]

Each scene runs once through the paper flow with the tallest plant's real height; the
``lai.ratio`` stage is then run again on its flow data without and with the planting geometry
(``--row-spacing`` / ``--plant-spacing``), and the ground area is compared with
``truth["plot"]["ground_area_m2"]`` (rows x plants per row x the two spacings, gaps included).
"""

from __future__ import annotations

import argparse

import laiflow
from laiflow.flow.context import RunContext, RunOptions
from laiflow.stages.lai import Ratio
from laiflow.synth import make_scene


def _row(layout: str, seed: int, **kw: int) -> str:
    scene = make_scene(layout=layout, seed=seed, **kw)
    t = scene.truth
    res = laiflow.run(scene.cloud, plant_height=t["tallest_plant_height_m"], progress=False)
    size = f" {kw['rows']}x{kw['plants_per_row']}" if kw else ""
    cells = [f"{layout}{size}", str(seed)]
    cells.append(f"{len(res.flow_data.plants)}/{len(t['plants'])}")
    for geometry in (False, True):
        opts = RunOptions(row_spacing_m=t["row_spacing_m"], plant_spacing_m=t["in_row_spacing_m"]) if geometry else None
        ctx = RunContext(options=opts or RunOptions(), stage_id="lai.ratio")
        m = Ratio().run(res.flow_data, ctx).metrics
        area = m["ground_area_m2"]
        err = "-" if area is None else f"{100 * (area / t['plot']['ground_area_m2'] - 1):+.1f} %"
        warned = " (mismatch warned)" if any(w["code"] == "plant_count_mismatch" for w in ctx.warnings) else ""
        cells.append(f"{m['ground_area_source']} {err}{warned}")
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", default="exp2,exp4,exp5,exp6")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--grid", default="3x5", help="also a grid of ROWSxPLANTS (empty: none)")
    a = ap.parse_args()
    print("| scene | seed | plants found | ground area, no geometry | ground area, geometry given |")
    print("|---|---|---|---|---|")
    for layout in a.layouts.split(","):
        for seed in range(a.seeds):
            print(_row(layout, seed), flush=True)
    if a.grid:
        r, p = (int(x) for x in a.grid.split("x"))
        for seed in range(a.seeds):
            print(_row("grid", seed, rows=r, plants_per_row=p), flush=True)


if __name__ == "__main__":
    main()
