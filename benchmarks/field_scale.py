"""Field plots at scale (issue 29): a 30- and a 200-plant plot through `paper-large` and the default flow.

    python benchmarks/field_scale.py generate --rows 4 --per-row 50 --density 8 --bend 0.5 --out /tmp/f200.ply
    python benchmarks/field_scale.py measure /tmp/f200.ply --flow paper-large [--flow laiflow] --json out.json

``generate`` makes the plot with :func:`laiflow.synth.field.make_field` (tiles of 5 plants per row,
metric, no random pose) and writes it with its truth; it reports its own time and peak memory.
``measure`` times, each in a fresh subprocess so the peak resident memory (VmHWM) is its own: the
floor of ``benchmarks/bench.py`` (read + KD-tree + 16-NN, :func:`bench.job_floor`), then each flow,
run twice when asked (``--geometry``): once with the plant height alone, once with the planting
geometry (row and in-row spacing) too. For each run: seconds per stage, peak memory, plants found
against the truth (a found stem base within 0.3 m of a true one, one to one), misses and extras,
the longest leaf, leaf area and the ground LAI against the truth.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

#: A found plant is the true one whose stem base lies within this distance (m, horizontal), one to one
#: (the brief's matching radius: 1.5 in-row spacings of the generator's 0.2 m).
MATCH_M = 0.3


def generate(a: argparse.Namespace) -> dict[str, Any]:
    import bench

    from laiflow.synth import write_scene
    from laiflow.synth.field import make_field

    t0 = time.perf_counter()
    f = make_field(
        rows=a.rows, plants_per_row=a.per_row, tile_plants=a.tile, seed=a.seed, density=a.density, row_bend_m=a.bend
    )
    gen_s = time.perf_counter() - t0
    write_scene(f, a.out)  # type: ignore[arg-type]  # FieldScene has the cloud, labels and truth it writes
    return {
        "path": a.out,
        "n_points": len(f.cloud),
        "n_plants": len(f.truth["plants"]),
        "n_leaves": len(f.truth["leaves"]),
        "generate_s": gen_s,
        "write_s": time.perf_counter() - t0 - gen_s,
        "peak_mb": bench._peak_mb(),
    }


def job_flow(path: str, flow: str, geometry: bool, overrides: list[str] | None = None) -> dict[str, Any]:
    """One flow on one plot, evaluated against its truth."""
    import bench
    from scipy.optimize import linear_sum_assignment

    import laiflow
    from laiflow.synth import load_truth

    truth, _ = load_truth(path)
    kw: dict[str, Any] = {"plant_height": truth["tallest_plant_height_m"]}
    if geometry:
        kw.update(row_spacing=truth["row_spacing_m"], plant_spacing=truth["in_row_spacing_m"])
    t0 = time.perf_counter()
    r = laiflow.run(path, flow, progress=False, overrides=list(overrides or []), **kw)
    total = time.perf_counter() - t0
    peak = bench._peak_mb()
    d = r.data
    Path(f"{path}.{flow}{'.geometry' if geometry else ''}{'.set' if overrides else ''}.result.json").write_text(
        json.dumps(d, default=str)
    )
    # found stem bases (input units = metres here: the plot is written metric) against the true ones
    found = np.array([p["base"] for p in d.get("plants", []) if p.get("base") is not None], float).reshape(-1, 3)
    true = np.array([p["base_m"] for p in truth["plants"]], float)
    dist = np.linalg.norm(found[:, None, :2] - true[None, :, :2], axis=2) if len(found) else np.zeros((0, len(true)))
    fi, ti = linear_sum_assignment(np.where(dist <= MATCH_M, dist, 1e6)) if len(found) else ([], [])
    ok = [(f, t) for f, t in zip(fi, ti) if dist[f, t] <= MATCH_M]
    lengths = [lf["length_m"] for lf in d.get("leaves", []) if lf.get("length_m") is not None]
    true_len = max((lf["midrib_length_m"] for lf in truth["leaves"]), default=None)

    # the ground LAI with the planting geometry from the same run, as lai.ratio computes it when it is given
    # (find_rows + plot_ground_area on the run's stem bases in the soil plane)
    from laiflow.geometry.area.projected import plane_basis
    from laiflow.geometry.plot import find_rows, plot_ground_area

    fd = r.flow_data
    axes = plane_basis(fd.up_vector())
    bases = np.asarray([p.base_m for p in fd.plants.values() if p.base_m is not None], float).reshape(-1, 3)
    spacing = {"row_spacing_m": truth["row_spacing_m"], "plant_spacing_m": truth["in_row_spacing_m"]}
    given = plot_ground_area(find_rows(bases @ axes.T, **spacing), None, **spacing)
    lai_given = d["leaf_area_m2"] / given.area_m2 if given is not None and d.get("leaf_area_m2") else None

    def err(est, ref):
        return None if est is None or not ref else float(est) / float(ref) - 1.0

    return {
        "flow": flow,
        "overrides": list(overrides or []),
        "geometry": geometry,
        "seconds": total,
        "stages": d["timings_s"],
        "peak_mb": peak,
        "n_points": len(r.cloud),
        "n_plants_found": len(found),
        "n_plants_true": len(true),
        "matched": len(ok),
        "missed": len(true) - len(ok),
        "extra": len(found) - len(ok),
        "median_match_m": float(np.median([dist[f, t] for f, t in ok])) if ok else None,
        "n_leaves": d.get("n_leaves"),
        "n_leaves_true": len(truth["leaves"]),
        "longest_leaf_m": max(lengths) if lengths else None,
        "longest_leaf_true_m": true_len,
        "leaf_area_m2": d.get("leaf_area_m2"),
        "leaf_area_error": err(d.get("leaf_area_m2"), truth["total_leaf_area_m2"]),
        "lai_ground": d.get("lai_ground"),
        "lai_ground_true": truth["plot"]["lai_ground"],
        "lai_ground_error": err(d.get("lai_ground"), truth["plot"]["lai_ground"]),
        "ground_area_m2": d.get("ground_area_m2"),
        "ground_area_true_m2": truth["plot"]["ground_area_m2"],
        "ground_area_source": d.get("ground_area_source"),
        "n_rows": (d.get("rows") or {}).get("n_rows"),
        "plants_per_row": [x["n_plants"] for x in (d.get("rows") or {}).get("rows", [])],
        "lai_ground_given_geometry": lai_given,
        "lai_ground_given_geometry_error": err(lai_given, truth["plot"]["lai_ground"]),
        "ground_area_given_geometry_m2": None if given is None else given.area_m2,
    }


def _child(code: str) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=7200)
    line = [x for x in out.stdout.splitlines() if x.startswith("@@")]
    if not line:
        return {"error": out.stderr[-2000:]}
    return json.loads(line[0][2:])


def measure(a: argparse.Namespace) -> dict[str, Any]:
    pre = f"import json,sys; sys.path.insert(0, {str(REPO / 'benchmarks')!r}); import bench, field_scale; "
    if a.floor_from:  # a floor measured before on the same file (its JSON: this script's or bench.job_floor's)
        floor = json.loads(Path(a.floor_from).read_text())
        floor = floor.get("floor", floor)
    else:
        floor = _child(pre + f"print('@@'+json.dumps(bench.job_floor({a.path!r})))")
    res: dict[str, Any] = {"path": a.path, "floor": floor}
    print(f"floor: {res['floor']}", file=sys.stderr, flush=True)
    res["runs"] = []
    for flow in a.flow:
        for geometry in (False, True) if a.geometry else (False,):
            run = _child(
                pre + f"print('@@'+json.dumps(field_scale.job_flow({a.path!r}, {flow!r}, {geometry!r}, {a.set!r})))"
            )
            if "seconds" in run:
                run["over_floor"] = run["seconds"] / res["floor"]["seconds"]
            print(f"{flow} geometry={geometry}: {json.dumps(run)}", file=sys.stderr, flush=True)
            res["runs"].append(run)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate")
    g.add_argument("--rows", type=int, default=4)
    g.add_argument("--per-row", type=int, default=50)
    g.add_argument("--tile", type=int, default=5)
    g.add_argument("--seed", type=int, default=29)
    g.add_argument("--density", type=float, default=8.0)
    g.add_argument("--bend", type=float, default=0.0)
    g.add_argument("--out", required=True)
    m = sub.add_parser("measure")
    m.add_argument("path")
    m.add_argument("--flow", action="append", default=None)
    m.add_argument("--set", action="append", default=[], help="STAGE.PARAM=VALUE, as laiflow run --set")
    m.add_argument("--geometry", action="store_true", help="each flow also with the planting geometry")
    m.add_argument(
        "--floor-from", default=None, help="JSON of a floor measured before on this file (not measured again)"
    )
    for p in (g, m):
        p.add_argument("--json", default=None, help="write the figures here too")
    a = ap.parse_args(argv)
    if a.cmd == "measure" and not a.flow:
        a.flow = ["paper-large"]
    res = generate(a) if a.cmd == "generate" else measure(a)
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        Path(a.json).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
