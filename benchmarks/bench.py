"""Speed and memory of laiflow against the floor and the hand-glued pipeline -> docs/performance.md.

    python benchmarks/bench.py [--sizes 100k 300k 1m 3m] [--out docs/performance.md] [--quick] [--repeat K]

Everything is measured in ONE run on this machine and reported as ratios as well as
seconds (shared machines are noisy):

- floor: read the cloud file, build a KD-tree, one 16-nearest-neighbour query over all
  points (scipy cKDTree, workers=-1) — the least any neighbourhood-based method costs;
- naive: what a user without laiflow glues together — Open3D plane RANSAC, statistical
  outlier removal, DBSCAN, one MiniSom lattice (PCA-initialised) per cluster, lattice
  triangle area, Eq. 8 scale — its time and its leaf-area error;
- laiflow: the default `laiflow` flow, per-stage seconds and peak resident memory.

Each measurement runs in a fresh subprocess so peak memory (ru_maxrss) is its own. The floor
and laiflow run ``--repeat`` times (default 2) at each size, in passes over all the sizes, and
each time reported is the fastest of its runs: a slow spell of the machine then has to last a
whole pass to change a growth exponent.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SIZES = {"100k": 0.55, "300k": 1.6, "1m": 5.3, "3m": 16.0}
#: The field series: N grows with the plot, not the sampling density (tiles of the 100k scene's density).
FIELD_TILES = {"100k": 1, "300k": 3, "1m": 10, "3m": 30}
PAPER_SOM_MS = 520.0
#: Runs of the floor and of laiflow at each size (``--repeat``).
REPEAT = 2


def _peak_mb() -> float:
    """Peak resident memory of this process (VmHWM: unlike ru_maxrss it is not inherited over fork+exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def job_floor(path: str) -> dict[str, Any]:
    from scipy.spatial import cKDTree

    import laiflow

    t0 = time.perf_counter()
    cloud = laiflow.read(path)
    t1 = time.perf_counter()
    tree = cKDTree(cloud.points)
    tree.query(cloud.points, k=16, workers=-1)
    t2 = time.perf_counter()
    peak = _peak_mb()
    # Not part of the floor: the same query asked in the tree's own leaf order (as laiflow's
    # neighbour stages ask it), cache-friendly, on a tree built as theirs are. How this grows
    # with N is what the scenes' geometry and this machine's caches leave to any 16-NN stage.
    t3 = time.perf_counter()
    otree = cKDTree(cloud.points, balanced_tree=False)
    otree.query(otree.data[otree.indices], k=16, workers=-1)
    t4 = time.perf_counter()
    return {
        "seconds": t2 - t0,
        "read_s": t1 - t0,
        "knn_s": t2 - t1,
        "knn_ordered_s": t4 - t3,
        "n_points": len(cloud),
        "peak_mb": peak,
    }


def job_laiflow(path: str, height: float) -> dict[str, Any]:
    import laiflow
    from laiflow.geometry.area.som import leaf_surface_area
    from laiflow.geometry.leaf.outline import fit_once

    t0 = time.perf_counter()
    result = laiflow.run(path, "laiflow", plant_height=height, progress=False)
    total = time.perf_counter() - t0
    fd = result.flow_data
    peak = _peak_mb()
    # SOM per-leaf timing on the same leaves (after the run, so it does not change its memory):
    # the whole estimator, and its parts: the leaf frame fit and outline (shared with traits.leaf
    # in the flow) and the SOM lattice on that frame (what the paper's 520 ms measures).
    ms, frame_ms, outline_ms, lattice_ms = [], [], [], []
    leaf_rows = fd.leaf_rows()
    for leaf in fd.leaves.values():
        pts = fd.metric(leaf_rows(leaf.id))
        t = time.perf_counter()
        try:
            leaf_surface_area(pts, midrib=leaf.midrib_m, rng=leaf.id)
            t1 = time.perf_counter()
            fit = fit_once(pts, midrib=leaf.midrib_m, rng=leaf.id)
            t2 = time.perf_counter()
            fit.outline()
            t2b = time.perf_counter()
            leaf_surface_area(pts, fit=fit)  # the outline is cached on the fit now
            t3 = time.perf_counter()
        except Exception:
            continue
        ms.append(1000 * (t1 - t))
        frame_ms.append(1000 * (t2 - t1))
        outline_ms.append(1000 * (t2b - t2))
        lattice_ms.append(1000 * (t3 - t2b))
    return {
        "seconds": total,
        "stages": result.data["timings_s"],
        "peak_mb": peak,
        "n_points": len(result.cloud),
        "leaf_area_m2": result.leaf_area_m2,
        "n_leaves": result.data["n_leaves"],
        "som_ms": ms,
        "som_frame_ms": frame_ms,
        "som_outline_ms": outline_ms,
        "som_lattice_ms": lattice_ms,
    }


def job_naive(path: str, height: float) -> dict[str, Any]:
    import open3d as o3d
    from minisom import MiniSom
    from scipy.spatial import cKDTree

    from laiflow.geometry.area.lattice import lattice_area

    t0 = time.perf_counter()
    pcd = o3d.io.read_point_cloud(path)
    pts = np.asarray(pcd.points)
    d, _ = cKDTree(pts[:: max(1, len(pts) // 20000)]).query(pts[:: max(1, len(pts) // 20000)], k=2)
    spacing = float(np.median(d[:, 1]))
    plane, inliers = pcd.segment_plane(distance_threshold=3 * spacing, ransac_n=3, num_iterations=1000)
    rest = pcd.select_by_index(inliers, invert=True)
    rest, _ = rest.remove_statistical_outlier(nb_neighbors=16, std_ratio=2.0)
    n = np.asarray(plane[:3]) / np.linalg.norm(plane[:3])
    rp = np.asarray(rest.points)
    h = rp @ n + plane[3] / np.linalg.norm(plane[:3])
    if np.median(h) < 0:
        h = -h
    s = height / float(h.max())
    labels = np.asarray(rest.cluster_dbscan(eps=4 * spacing, min_points=10))
    area = 0.0
    for c in range(labels.max() + 1):
        cp = rp[labels == c] * s
        if len(cp) < 50:
            continue
        som = MiniSom(10, 10, 3, sigma=1.5, learning_rate=0.5, random_seed=0)
        som.pca_weights_init(cp)
        som.train(cp, 2000, random_order=True)
        area += lattice_area(som.get_weights())
    return {
        "seconds": time.perf_counter() - t0,
        "leaf_area_m2": area,
        "peak_mb": _peak_mb(),
        "n_clusters": int(labels.max() + 1),
    }


def write_field(n_tiles: int, path: Path, *, seed: int = 0, density: float = SIZES["100k"]) -> dict[str, Any]:
    """A field of ``n_tiles`` 6-plant plots (exp6, seeds ``seed ..``) side by side at one sampling density.

    Each plot is generated in metres without the random pose (``transform=False``, soil at z = 0) and
    moved to its own place on a grid of plots 0.5 m apart; the rows are shuffled together, as in a
    single scan. Returns the field's truth: total leaf area and the tallest plant.
    """
    from laiflow.cloud import Cloud
    from laiflow.io import write
    from laiflow.synth import make_scene

    per_row = int(np.ceil(np.sqrt(n_tiles)))
    parts, colours, area, tallest = [], [], 0.0, 0.0
    x0 = y0 = row_depth = 0.0
    for i in range(n_tiles):
        sc = make_scene(layout="exp6", seed=seed + i, density=density, transform=False)
        p = sc.metric_points()
        lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
        if i and i % per_row == 0:  # next row of plots
            x0, y0, row_depth = 0.0, y0 + row_depth + 0.5, 0.0
        parts.append(p + np.r_[x0 - lo[0], y0 - lo[1], 0.0])
        colours.append(sc.cloud.colors if sc.cloud.colors is not None else np.full((len(p), 3), 0.5, np.float32))
        x0 += float(hi[0] - lo[0]) + 0.5
        row_depth = max(row_depth, float(hi[1] - lo[1]))
        area += float(sc.truth["total_leaf_area_m2"])
        tallest = max(tallest, float(sc.truth["tallest_plant_height_m"]))
    pts, col = np.concatenate(parts), np.concatenate(colours)
    perm = np.random.default_rng(seed).permutation(len(pts))
    write(Cloud(pts[perm], colors=col[perm]), path, labels=False)
    return {"total_leaf_area_m2": area, "tallest_plant_height_m": tallest, "n_tiles": n_tiles, "n_points": len(pts)}


def child(kind: str, path: str, height: float) -> dict[str, Any]:
    """Run one measurement in a fresh interpreter and return its JSON."""
    code = (
        f"import json,sys; sys.path.insert(0, {str(REPO / 'benchmarks')!r}); import bench; "
        f"print('@@'+json.dumps(bench.job_{kind}({path!r}{'' if kind == 'floor' else f', {height!r}'})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=3600)
    line = [l for l in out.stdout.splitlines() if l.startswith("@@")]
    if not line:
        raise RuntimeError(f"{kind} on {path} failed:\n{out.stderr[-3000:]}")
    return json.loads(line[0][2:])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="*", default=list(SIZES))
    ap.add_argument(
        "--out", default=None, help="default docs/performance.md; with --quick, nothing is written unless given"
    )
    ap.add_argument(
        "--quick", action="store_true", help="smoke run: the smallest size only, results not written to docs"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--naive-max",
        type=int,
        default=1_500_000,
        metavar="N",
        help="run the naive pipeline only up to N points (its DBSCAN passed 18 GB at 3 M points here)",
    )
    ap.add_argument(
        "--batch",
        type=int,
        default=4,
        metavar="N",
        help="also time laiflow batch on N scenes with 1 and then 2 workers (0: skip)",
    )
    ap.add_argument(
        "--large", action="store_true", help="also measure peak memory of the paper-large flow on a ~10 M-point plot"
    )
    ap.add_argument(
        "--no-field",
        action="store_true",
        help="skip the field series (the same sizes reached by more plots at one sampling density)",
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=REPEAT,
        metavar="K",
        help="time the floor and laiflow K times at each size, in K passes over the sizes, and keep each "
        "size's fastest (the machine's speed wanders by 2x within minutes; --quick: 1)",
    )
    a = ap.parse_args(argv)
    from laiflow.synth import make_scene, write_scene

    sizes = a.sizes[:1] if a.quick else a.sizes
    repeat = 1 if a.quick else max(1, a.repeat)
    rows = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = []
        for label in sizes:
            scene = make_scene(layout="exp6", seed=a.seed, density=SIZES[label])
            path = str(Path(tmp) / f"scene-{label}.ply")
            write_scene(scene, path)
            scenes.append((label, path, scene.truth))
            del scene
        timed = _timed_passes(
            [(label, path, float(truth["tallest_plant_height_m"])) for label, path, truth in scenes], repeat
        )
        for label, path, truth in scenes:
            if timed[label][0]["n_points"] <= a.naive_max:
                nv = child("naive", path, float(truth["tallest_plant_height_m"]))
            else:  # measured here: Open3D's DBSCAN passed 18 GB at 3 M points before it was stopped
                nv = {
                    "seconds": None,
                    "leaf_area_m2": None,
                    "peak_mb": None,
                    "skipped": f"over --naive-max {a.naive_max:,} points",
                }
            floor, lf = timed[label]
            rows.append(
                {
                    "size": label,
                    "truth_area_m2": truth["total_leaf_area_m2"],
                    "floor": floor,
                    "laiflow": lf,
                    "naive": nv,
                    "passes": repeat,
                }
            )
        field = []
        if not a.quick and not a.no_field:
            plots = []
            for label in sizes:
                fpath = Path(tmp) / f"field-{label}.ply"
                plots.append((label, fpath, write_field(FIELD_TILES[label], fpath, seed=a.seed)))
            timed = _timed_passes(
                [(label, str(fpath), float(truth["tallest_plant_height_m"])) for label, fpath, truth in plots],
                repeat,
                tag="field ",
            )
            for label, fpath, truth in plots:
                fpath.unlink()
                floor, lf = timed[label]
                field.append(
                    {
                        "size": label,
                        "n_tiles": truth["n_tiles"],
                        "truth_area_m2": truth["total_leaf_area_m2"],
                        "floor": floor,
                        "laiflow": lf,
                        "passes": repeat,
                    }
                )
        batch = run_batch_speedup(Path(tmp), a.batch) if a.batch and not a.quick else None
        large = run_large(Path(tmp)) if a.large and not a.quick else None
    wall = time.perf_counter() - t_start
    if a.quick and a.out is None:
        print(json.dumps(rows, indent=1))
        return 0
    a.out = a.out or str(REPO / "docs" / "performance.md")
    Path(a.out).with_suffix(".json").write_text(
        json.dumps({"rows": rows, "field": field, "batch": batch, "large": large}, indent=1)
    )
    old = Path(a.out).read_text(encoding="utf-8") if Path(a.out).exists() else ""
    page = render(rows, a, wall, batch, large, field)
    for heading in KEPT_SECTIONS:
        page = keep_section(page, old, heading)
    Path(a.out).write_text(page)
    print(Path(a.out).read_text())
    return 0


#: The section ``benchmarks/per_leaf.py`` measures, written by hand into the page: a new page keeps it.
PER_LEAF_SECTION = "## Per-leaf estimator time"
#: The section ``benchmarks/field_scale.py`` measures (30- and 200-plant plots), written by hand too.
FIELD_SECTION = "## Field plots of 30 and 200 plants"
#: Hand-measured sections a new page carries over from the old one, in this order.
KEPT_SECTIONS = (PER_LEAF_SECTION, FIELD_SECTION)


def keep_section(new: str, old: str, heading: str) -> str:
    """``new`` with the section ``heading`` of ``old`` (up to its next ``## `` heading) carried over, placed
    before ``new``'s "Seconds per stage" section (else at its end); ``new`` as it is when ``old`` has none."""
    start = old.find(heading + "\n")
    if start < 0 or heading + "\n" in new:
        return new
    end = old.find("\n## ", start + len(heading))
    section = old[start : len(old) if end < 0 else end + 1].rstrip("\n") + "\n\n"
    at = new.find("## Seconds per stage")
    if at < 0:
        return new.rstrip("\n") + "\n\n" + section.rstrip("\n") + "\n"
    return new[:at] + section + new[at:]


def _timed_passes(inputs: list[tuple[str, str, float]], repeat: int, tag: str = "") -> dict[str, tuple[dict, dict]]:
    """The floor and laiflow on each ``(label, path, plant height)`` input, in ``repeat`` passes over all of them.

    The inputs in turn within a pass: a slow spell of the machine lands on different inputs in
    different passes. Returns each label's fastest floor and laiflow runs (:func:`_fastest`).
    """
    floors: dict[str, list] = {label: [] for label, _, _ in inputs}
    runs: dict[str, list] = {label: [] for label, _, _ in inputs}
    for k in range(repeat):
        for label, path, h in inputs:
            floors[label].append(child("floor", path, h))
            runs[label].append(child("laiflow", path, h))
            print(
                f"pass {k + 1}/{repeat} {tag}{label}: {floors[label][-1]['n_points']} points, "
                f"floor {floors[label][-1]['seconds']:.2f} s, laiflow {runs[label][-1]['seconds']:.2f} s",
                file=sys.stderr,
            )
    return {label: (_fastest(floors[label]), _fastest(runs[label])) for label in floors}


def _fastest(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One measurement from several of the same job: each time its least over the runs.

    ``seconds`` and every stage's seconds take their own minimum, and the per-leaf lists their
    element-wise minimum (the flow is deterministic: the same leaves in the same order, which is
    checked); peak memory takes the largest. ``seconds_runs`` keeps every run's total.
    """
    best = dict(min(runs, key=lambda r: r["seconds"]))
    best["seconds_runs"] = [r["seconds"] for r in runs]
    best["peak_mb"] = max(r["peak_mb"] for r in runs)
    if "stages" in best:
        best["stages"] = {s: min(r["stages"].get(s, np.inf) for r in runs) for s in runs[0]["stages"]}
    for key in ("som_ms", "som_frame_ms", "som_outline_ms", "som_lattice_ms"):
        if key in best and len({len(r[key]) for r in runs}) == 1:
            best[key] = [float(v) for v in np.min([r[key] for r in runs], axis=0)]
    for key in ("read_s", "knn_s", "knn_ordered_s"):
        if key in best:
            best[key] = min(r[key] for r in runs)
    return best


#: Stages shorter than this at every size are not judged on growth: their times are the timer's and the
#: scheduler's (lai.ratio takes well under a millisecond), and they cannot change the whole run's growth.
MIN_JUDGED_S = 0.1
#: Allowance on a growth exponent for the machine's noise.
ALLOWANCE = 0.05


def _growth(rows: list[dict], stages: list[str]) -> dict[str, Any]:
    """How the stages grow over ``rows``, and the bound they are judged against.

    Returns the steepest judged stage (``worst``, ``exponent``; None and nan when none is judged), the
    exponents of N log N (``nlogn``), of the floor (``floor``) and of the floor's 16-NN query asked in the
    tree's order (``ordered``, nan when not measured), the ``bound`` — the larger of N log N's and the
    floor's exponent, plus :data:`ALLOWANCE` — whether the steepest stage is within it (``met``), and the
    stages too short to judge (``skipped``, under :data:`MIN_JUDGED_S` at every size).

    The floor is an N log N computation (a KD-tree built and queried) on the same inputs in the same
    run, so its exponent is what N log N grows at on this machine's caches at these sizes: between runs
    of the same code it moved from 1.14 to 1.37 on the densified scenes, the theoretical 1.08 never.
    """
    ns = [r["laiflow"]["n_points"] for r in rows]
    nlogn = _slope(ns, [n * np.log(n) for n in ns])
    floor = _slope(ns, [r["floor"]["seconds"] for r in rows])
    ordered = _slope(ns, [r["floor"].get("knn_ordered_s", 0.0) for r in rows])
    times = {s: [r["laiflow"]["stages"].get(s, 0.0) for r in rows] for s in stages}
    judged = {s: _slope(ns, ts) for s, ts in times.items() if max(ts) >= MIN_JUDGED_S}
    worst = max(judged, key=lambda s: judged[s]) if judged else None
    e = judged[worst] if worst is not None else float("nan")
    bound = max(nlogn, floor if np.isfinite(floor) else nlogn) + ALLOWANCE
    return {
        "worst": worst,
        "exponent": e,
        "nlogn": nlogn,
        "floor": floor,
        "ordered": ordered,
        "bound": bound,
        "met": worst is None or e <= bound,
        "skipped": [s for s in stages if s not in judged],
    }


def _growth_line(g: dict[str, Any], where: str, ok: Any) -> str:
    """The target line of :func:`_targets` for one series' :func:`_growth`."""
    head = (
        f"- no stage grows faster than N log N, {where}: steepest {g['worst']} {g['exponent']:.2f} against "
        f"{g['bound']:.2f} — {ok(g['met'])}"
        if g["worst"] is not None
        else f"- no stage grows faster than N log N, {where}: no stage takes {MIN_JUDGED_S:g} s at any size — met"
    )
    tail = (
        f" (the bound: the larger of N log N's own exponent over these sizes, {g['nlogn']:.2f}, and the floor's "
        f"measured on the same inputs in this run, {g['floor']:.2f}, + {ALLOWANCE:g} for noise"
        + (
            f"; the floor's 16-NN query asked in the tree's order, as laiflow's stages ask it, grows {g['ordered']:.2f}"
            if np.isfinite(g["ordered"])
            else ""
        )
        + ")"
    )
    skipped = f"; not judged, under {MIN_JUDGED_S:g} s at every size: {', '.join(g['skipped'])}" if g["skipped"] else ""
    return head + tail + skipped + "."


def _targets(rows: list[dict], stages: list[str], large: dict | None, field: list[dict] | None = None) -> list[str]:
    """One line per target of issue #7: the measured value and whether it holds."""

    def ok(flag: bool) -> str:
        return "met" if flag else "**not met**"

    out = []
    one_m = [r for r in rows if 0.5e6 <= r["laiflow"]["n_points"] <= 2e6]
    for r in one_m:
        ratio = r["laiflow"]["seconds"] / r["floor"]["seconds"]
        out.append(
            f"- {r['laiflow']['n_points']:,} points end to end within 3× the floor: {ratio:.2f}× — {ok(ratio <= 3.0)}."
        )
        mb = r["laiflow"]["peak_mb"]
        out.append(
            f"- peak memory at {r['laiflow']['n_points']:,} points ≤ 2 GB: {mb / 1024:.2f} GB — {ok(mb <= 2048)}."
        )
    whole = [float(np.median(r["laiflow"]["som_ms"])) for r in rows if r["laiflow"]["som_ms"]]
    lattice = [float(np.median(r["laiflow"]["som_lattice_ms"])) for r in rows if r["laiflow"].get("som_lattice_ms")]
    if whole:
        out.append(
            f"- SOM median ≤ 10 ms per leaf, against the paper's {PAPER_SOM_MS:.0f} ms for its SOM alone: "
            f"the SOM lattice on a fitted frame (the same step) {min(lattice):.1f}–{max(lattice):.1f} ms median "
            f"per scene — {ok(max(lattice) <= 10.0)}. Beside it, the whole per-leaf estimator "
            f"{min(whole):.1f}–{max(whole):.1f} ms ({PAPER_SOM_MS / max(whole):.0f}–{PAPER_SOM_MS / min(whole):.0f}× "
            "under the paper's SOM alone): it adds the "
            "leaf frame fit and outline, which the paper's SOM has no counterpart to and `traits.leaf` measures on too."
        )
    if len(rows) >= 2:
        out.append(_growth_line(_growth(rows, stages), "on the 6-plant scenes sampled ever denser", ok))
    if field and len(field) >= 2:
        out.append(
            _growth_line(_growth(field, stages), "on a field that grows by plots at one sampling density (below)", ok)
        )
    if large and "error" not in large:
        out.append(
            f"- {large['n_points']:,} points fit in 24 GB: {large['peak_mb'] / 1024:.1f} GB peak "
            "through `paper-large` — "
            f"{ok(large['peak_mb'] <= 24 * 1024)}."
        )
    return out


def _stage_table(series: list[dict], stages: list[str]) -> list[str]:
    """Seconds per stage at each size of ``series``, each stage's growth exponent and that exponent less the
    floor's (how much faster than the floor it grows); then the floor, and its 16-NN query asked in the
    tree's order, as rows of their own. Stages too short to judge (:data:`MIN_JUDGED_S`) are marked."""
    ns = [r["laiflow"]["n_points"] for r in series]
    g = _growth(series, stages)
    out = [
        "| stage | " + " | ".join(f"{n:,}" for n in ns) + " | exponent | against the floor's |",
        "|---|" + "---|" * (len(ns) + 2),
    ]
    rows = [(s, [r["laiflow"]["stages"].get(s, 0.0) for r in series]) for s in stages]
    for name, key in (
        ("floor (read + KD-tree + 16-NN)", "seconds"),
        ("reference: 16-NN query in the tree's order", "knn_ordered_s"),
    ):
        if all(key in r["floor"] for r in series):
            rows.append((name, [r["floor"][key] for r in series]))
    for name, ts in rows:
        e = _slope(ns, ts)
        rel = (
            "not judged (too short)"
            if name in g["skipped"]
            else ""
            if name.startswith("floor")
            else f"{e - g['floor']:+.2f}"
        )
        exp = f"{e:.2f}" if np.isfinite(e) else "– (timed as 0 s)"
        out.append(f"| {name} | " + " | ".join(f"{t:.2f}" for t in ts) + f" | {exp} | {rel} |")
    return out


def _slope(ns: list[float], ts: list[float]) -> float:
    ok = [(n, t) for n, t in zip(ns, ts) if t > 0]
    if len(ok) < 2:
        return float("nan")
    x, y = np.log([o[0] for o in ok]), np.log([o[1] for o in ok])
    return float(np.polyfit(x, y, 1)[0])


def run_batch_speedup(tmp: Path, n: int) -> dict[str, Any]:
    """Wall time of ``laiflow batch`` over n scenes with 1 and with 2 local workers."""
    from laiflow.synth import make_scene, write_scene

    folder = tmp / "batch-in"
    folder.mkdir()
    heights = ["input,plant_height_m"]
    for i in range(n):
        sc = make_scene(layout="exp4", seed=100 + i, density=0.8)
        write_scene(sc, folder / f"plot{i}.ply")
        heights.append(f"plot{i}.ply,{sc.truth['tallest_plant_height_m']}")
    (tmp / "heights.csv").write_text("\n".join(heights) + "\n")
    out: dict[str, Any] = {"n_inputs": n, "n_points": None}
    for workers in (1, 2):
        t0 = time.perf_counter()
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "laiflow",
                "batch",
                str(folder),
                "--heights",
                str(tmp / "heights.csv"),
                "--out",
                str(tmp / f"batch-out-{workers}"),
                "--workers",
                str(workers),
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            timeout=3600,
        )
        out[f"seconds_{workers}"] = time.perf_counter() - t0
        out[f"exit_{workers}"] = proc.returncode
    out["speedup"] = out["seconds_1"] / out["seconds_2"]
    return out


def run_large(tmp: Path) -> dict[str, Any]:
    """Peak memory of the paper-large flow (voxel.downsample first) on a ~10 M-point plot."""
    from laiflow.synth import make_scene, write_scene

    sc = make_scene(layout="grid", rows=2, plants_per_row=4, seed=7, density=68.0)
    path = tmp / "large.ply"
    write_scene(sc, path)
    n, h = len(sc.cloud), float(sc.truth["tallest_plant_height_m"])
    del sc
    code = (
        f"import json,sys,time; sys.path.insert(0, {str(REPO / 'benchmarks')!r}); import bench, laiflow; "
        "t=time.perf_counter(); "
        f"r=laiflow.run({str(path)!r}, 'paper-large', plant_height={h!r}, progress=False); "
        "print('@@'+json.dumps({'seconds': time.perf_counter()-t, 'peak_mb': bench._peak_mb(), "
        "'leaf_area_m2': r.leaf_area_m2}))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=7200)
    line = [l for l in proc.stdout.splitlines() if l.startswith("@@")]
    res = json.loads(line[0][2:]) if line else {"error": proc.stderr[-500:]}
    res["n_points"] = n
    return res


def render(
    rows: list[dict],
    a: argparse.Namespace,
    wall: float,
    batch: dict | None = None,
    large: dict | None = None,
    field: list[dict] | None = None,
) -> str:
    cmd = (
        "python benchmarks/bench.py"
        + (f" --sizes {' '.join(a.sizes)}" if a.sizes != list(SIZES) else "")
        + (" --large" if getattr(a, "large", False) else "")
        + (f" --repeat {a.repeat}" if getattr(a, "repeat", REPEAT) != REPEAT else "")
    )
    passes = rows[0].get("passes", 1) if rows else 1
    L = [
        "# Performance",
        "",
        f"Measured by `{cmd}` in one run on this machine ({os.cpu_count()} cores, "
        f"{platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}), {time.strftime('%Y-%m-%d')}, {wall:.0f} s in all. "
        "Raw numbers: `performance.json`.",
        "Scenes: `make_scene(layout='exp6', seed=0, density=...)` written as binary PLY; "
        "each measurement in a fresh subprocess (peak RSS its own).",
        (
            f"The floor and laiflow ran {passes} times at each size, in {passes} passes over the sizes; "
            "every time below is the fastest "
            "of its runs (each stage's, and each leaf's, on its own), peak memory the largest. "
            "The naive pipeline ran once."
            if passes > 1
            else "Each measurement ran once."
        ),
        "",
        "## End to end, with ratios to the floor measured in the same run",
        "",
        "| points | floor s (read + KD-tree + 16-NN) | laiflow s | laiflow / floor | laiflow peak MB "
        "| laiflow area error | naive s | naive / floor | naive area error |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f, l, n = r["floor"], r["laiflow"], r["naive"]
        le = abs((l["leaf_area_m2"] or 0) - r["truth_area_m2"]) / r["truth_area_m2"]
        if n.get("seconds") is None:
            naive_cells = f"not run ({n.get('skipped')}) | – | – |"
        else:
            ne = abs(n["leaf_area_m2"] - r["truth_area_m2"]) / r["truth_area_m2"]
            naive_cells = f"{n['seconds']:.2f} | {n['seconds'] / f['seconds']:.1f}× | {100 * ne:.1f} % |"
        L.append(
            f"| {f['n_points']:,} | {f['seconds']:.2f} | {l['seconds']:.2f} | {l['seconds'] / f['seconds']:.1f}× "
            f"| {l['peak_mb']:.0f} | {100 * le:.1f} % | {naive_cells}"
        )
    stages = list(rows[0]["laiflow"]["stages"]) if rows else []
    L += ["", "## The issue's targets, as measured in this run", ""] + _targets(rows, stages, large, field)
    L += [
        "",
        "## Seconds per stage, and growth exponent (slope of log t against log N; N log N ≈ 1.05–1.1)",
        "",
        "The last column is the exponent less the floor's in this run: above +0.05 a stage grows faster than the "
        "floor, an N log N computation on the same inputs, grows on this machine.",
        "",
    ] + _stage_table(rows, stages)
    if field:
        L += [
            "",
            "## Growth at one sampling density: a field of plots",
            "",
            "The sizes above are reached by sampling the same six plants ever denser "
            f"(density {', '.join(f'{SIZES[r]:g}' for r in (row['size'] for row in rows))}), "
            "so a point's neighbourhood changes with N (at the higher densities the 2 mm depth noise is thicker than "
            "a point's 16-neighbour radius) and a neighbour query costs more per point, the floor's as much as "
            "laiflow's. Here N grows the way a field does: `write_field` lays out "
            f"{', '.join(str(r['n_tiles']) for r in field)} 6-plant plots "
            f"(exp6, seeds {a.seed}.., density {SIZES['100k']:g}, "
            "no random pose) 0.5 m apart in one cloud.",
            "",
            "| points | plots | floor s | laiflow s | laiflow / floor | leaves | laiflow area error "
            "| whole SOM median ms |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in field:
            f, l = r["floor"], r["laiflow"]
            le = ((l["leaf_area_m2"] or 0) - r["truth_area_m2"]) / r["truth_area_m2"]
            L.append(
                f"| {f['n_points']:,} | {r['n_tiles']} | {f['seconds']:.2f} | {l['seconds']:.2f} "
                f"| {l['seconds'] / f['seconds']:.1f}× | "
                f"{l['n_leaves']} | {100 * le:+.1f} % | {np.median(l['som_ms'] or [np.nan]):.1f} |"
            )
        L += [""] + _stage_table(field, stages)
    L += [
        "",
        "## SOM per leaf",
        "",
        "`leaf_surface_area` per leaf of the run (wall clock), and its parts timed separately: the leaf frame fit",
        "(midrib spline and surface) and the leaf outline, both shared with `traits.leaf` in the flow, and the SOM",
        "lattice on that frame (batch SOM, border fix, supported squares: the step the paper's 520 ms measures).",
        "",
        "| points | leaves | whole median ms | whole p90 ms | frame fit median ms | outline median ms "
        "| SOM lattice median ms | SOM lattice p90 ms | paper (MATLAB) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lf = r["laiflow"]
        ms = np.array(lf["som_ms"] or [np.nan])
        fr = np.array(lf.get("som_frame_ms") or [np.nan])
        ol = np.array(lf.get("som_outline_ms") or [np.nan])
        la = np.array(lf.get("som_lattice_ms") or [np.nan])
        L.append(
            f"| {lf['n_points']:,} | {len(lf['som_ms'])} | {np.median(ms):.1f} | {np.percentile(ms, 90):.1f} | "
            f"{np.median(fr):.1f} | {np.median(ol):.1f} | {np.median(la):.1f} | {np.percentile(la, 90):.1f} "
            f"| {PAPER_SOM_MS:.0f} |"
        )
    if batch:
        L += [
            "",
            "## Batches on Dask: 1 against 2 local workers",
            "",
            f"`laiflow batch` over {batch['n_inputs']} synthetic 4-plant scenes (exp4, density 0.8) with `--heights`:",
            "",
            "| workers | wall s | exit |",
            "|---|---|---|",
            f"| 1 | {batch['seconds_1']:.1f} | {batch['exit_1']} |",
            f"| 2 | {batch['seconds_2']:.1f} | {batch['exit_2']} |",
            "",
            f"Speed-up 1 → 2 workers: {batch['speedup']:.2f}×.",
        ]
    if large:
        L += ["", "## Large clouds", ""]
        if "error" in large:
            L.append(f"The ~10 M-point run failed: `{large['error']}`")
        else:
            L.append(
                f"`paper-large` (voxel.downsample, then the paper flow; labels carried back to every row) on a "
                f"{large['n_points']:,}-point plot: {large['seconds']:.0f} s, "
                f"peak resident memory {large['peak_mb'] / 1024:.1f} GB."
            )
    L += ["", "Peak memory at each size is the `laiflow peak MB` column above (VmHWM of the run's own process)."]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
