"""Where the time of the default ``laiflow`` flow goes: per-stage seconds against the floor, or a pyinstrument profile.

    python benchmarks/profile_stages.py [--sizes 100k 1m] [--repeat 1] [--pyinstrument] [--cache /tmp/perf]

Scenes are ``make_scene(layout="exp6", seed=0, density=...)`` (the sizes of
``benchmarks/bench.py``), generated once and cached as binary PLY in `--cache`.
For each size it measures, in this one process (so the machine's load is shared):

- the floor of ``bench.py``: read the file, build a cKDTree, one 16-NN query
  over all points with ``workers=-1``;
- the ``laiflow`` flow end to end, with ``result.data["timings_s"]`` per stage;
- with ``--pyinstrument``, a call-tree profile of one more run (the slowest
  frames, not written anywhere unless ``--html DIR``).

Timings on a shared machine are noisy: read the ratios to the floor, and use
``--repeat`` to take the best of several runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SIZES = {"100k": 0.55, "300k": 1.6, "1m": 5.3, "3m": 16.0}

logger = logging.getLogger("profile_stages")


def cached_scene(label: str, cache: Path, *, seed: int = 0) -> tuple[Path, float]:
    """Path of the cached scene of size `label` (generated on first use) and its tallest plant height, metres."""
    from laiflow.synth import make_scene, write_scene
    from laiflow.synth.files import truth_paths

    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"scene-{label}.ply" if seed == 0 else cache / f"scene-{label}-seed{seed}.ply"
    json_path, _ = truth_paths(path)
    if not (path.exists() and json_path.exists()):
        logger.info("generating %s scene (density %g) into %s", label, SIZES[label], path)
        write_scene(make_scene(layout="exp6", seed=seed, density=SIZES[label]), path)
    truth = json.loads(json_path.read_text())
    return path, float(truth["tallest_plant_height_m"])


def floor_seconds(path: Path) -> dict[str, float]:
    """The floor of bench.py: read + cKDTree + one 16-NN query over all points (workers=-1)."""
    from scipy.spatial import cKDTree

    import laiflow

    t0 = time.perf_counter()
    cloud = laiflow.read(str(path))
    t1 = time.perf_counter()
    tree = cKDTree(cloud.points)
    tree.query(cloud.points, k=16, workers=-1)
    t2 = time.perf_counter()
    return {"seconds": t2 - t0, "read_s": t1 - t0, "knn_s": t2 - t1, "n_points": len(cloud)}


def run_flow(path: Path, height: float, *, profiler: Any = None) -> dict[str, Any]:
    """One ``laiflow`` run: total seconds, per-stage seconds and the headline numbers."""
    import laiflow

    if profiler is not None:
        profiler.start()
    t0 = time.perf_counter()
    result = laiflow.run(str(path), "laiflow", plant_height=height, progress=False)
    total = time.perf_counter() - t0
    if profiler is not None:
        profiler.stop()
    d = result.data
    return {
        "seconds": total,
        "stages": dict(d["timings_s"]),
        "leaf_area_m2": d["leaf_area_m2"],
        "n_leaves": d["n_leaves"],
        "n_plants": d["n_plants"],
        "ground_normal": d["ground_plane"],
        "point_classes": d["point_classes"],
    }


def report(label: str, floor: dict[str, float], runs: list[dict[str, Any]]) -> str:
    """Table of the best-of-`runs` stage seconds and their share, with the ratio to the floor."""
    best = min(runs, key=lambda r: r["seconds"])
    stages = {s: min(r["stages"][s] for r in runs) for s in best["stages"]}
    total = best["seconds"]
    lines = [
        f"== {label}: {floor['n_points']:,} points; floor {floor['seconds']:.2f} s "
        f"(read {floor['read_s']:.2f} + kd/16-NN {floor['knn_s']:.2f}); laiflow {total:.2f} s "
        f"= {total / floor['seconds']:.2f} x floor (best of {len(runs)})",
        f"   {'stage':<30} {'s':>8} {'share':>7} {'x floor':>8}",
    ]
    for s, t in sorted(stages.items(), key=lambda kv: -kv[1]):
        lines.append(f"   {s:<30} {t:8.2f} {100 * t / total:6.1f}% {t / floor['seconds']:8.2f}")
    rest = total - sum(stages.values())
    lines.append(f"   {'(read, result, outside stages)':<30} {rest:8.2f} {100 * rest / total:6.1f}%")
    lines.append(
        f"   leaf area {best['leaf_area_m2']} m2, {best['n_leaves']} leaves, {best['n_plants']} plants, "
        f"classes {best['point_classes']}"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="*", default=["100k", "1m"], choices=list(SIZES))
    ap.add_argument("--repeat", type=int, default=1, help="flow runs per size (best one reported)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/perf"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--pyinstrument", action="store_true", help="profile one extra run with pyinstrument (not a dependency)"
    )
    ap.add_argument("--html", type=Path, default=None, help="with --pyinstrument: also write DIR/profile-<size>.html")
    ap.add_argument("--json", type=Path, default=None, help="write all measurements to this JSON file")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    out: dict[str, Any] = {}
    for label in a.sizes:
        path, height = cached_scene(label, a.cache, seed=a.seed)
        floor = floor_seconds(path)
        runs = [run_flow(path, height) for _ in range(max(1, a.repeat))]
        print(report(label, floor, runs), flush=True)
        out[label] = {"floor": floor, "runs": runs}
        if a.pyinstrument:
            try:
                from pyinstrument import Profiler
            except ImportError:
                print("pyinstrument is not installed: pip install pyinstrument", file=sys.stderr)
                return 2
            prof = Profiler(interval=0.005)
            run_flow(path, height, profiler=prof)
            print(prof.output_text(unicode=False, color=False, show_all=False), flush=True)
            if a.html is not None:
                a.html.mkdir(parents=True, exist_ok=True)
                (a.html / f"profile-{label}.html").write_text(prof.output_html())
    if a.json is not None:
        a.json.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
