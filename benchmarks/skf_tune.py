"""SKF segmentation parameters on the ``tune`` family: leaf recall / precision and total-area error per setting.

    python benchmarks/skf_tune.py [--seeds 0,1,2,3,4] [--workers 2] \
        [--set segment.skf.max_skip=1 --set segment.skf.max_stub_length=3.0 ...]

The scenes are the ``tune`` family's layouts (exp1-6, today's generator, no shape or scan model)
at each seed, written once under ``--scenes``; each runs through the default flow with its
tallest plant's real height, once with the defaults and once per ``--set`` (one override at a
time), and is compared with its truth (leaf instances matched at IoU >= 0.5). Prints one line
per setting: mean recall, precision, (recall + precision) / 2 and mean absolute total-area error
over the scenes, then the scenes a setting changed. Used to re-choose ``segment.skf.max_skip``
and ``segment.skf.max_stub_length`` (docs/method.md, SKF measurements).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np


def _write(args: tuple[str, int, str]) -> str:
    from laiflow.synth import make_scene, write_scene

    layout, seed, folder = args
    path = Path(folder) / f"{layout}-s{seed}.ply"
    if not path.exists():
        write_scene(make_scene(layout=layout, seed=seed), path)
    return str(path)


def _measure(args: tuple[str, str | None]) -> dict[str, Any]:
    import laiflow
    from laiflow.evaluate import compare_with_truth
    from laiflow.synth import load_truth

    path, override = args
    loaded = load_truth(path)
    assert loaded is not None, f"{path}: no truth beside it"
    truth, labels = loaded
    res = laiflow.run(
        path, plant_height=truth["tallest_plant_height_m"], overrides=[override] if override else None, progress=False
    )
    c = compare_with_truth(res, truth, labels)
    return {
        "scene": Path(path).stem,
        "setting": override or "defaults",
        "recall": float(c["leaf_recall"]),
        "precision": float(c["leaf_precision"]),
        "total": float(c["total_area_error"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenes", default="laiflow-out/skf-tune", help="folder for the generated scenes")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="stage.param=value, one per run")
    a = ap.parse_args()
    from laiflow.synth.families import family_scenes

    Path(a.scenes).mkdir(parents=True, exist_ok=True)
    layouts = [s.kwargs["layout"] for s in family_scenes("tune")]
    jobs = [(lay, int(s), a.scenes) for s in a.seeds.split(",") for lay in layouts]
    with ProcessPoolExecutor(a.workers) as ex:
        paths = list(ex.map(_write, jobs))
        rows = list(ex.map(_measure, [(p, o) for o in [None, *a.sets] for p in paths]))
    base = {r["scene"]: r for r in rows if r["setting"] == "defaults"}
    print(f"{len(paths)} tune scenes (exp1-6 x seeds {a.seeds})")
    print("| setting | recall % | precision % | (R+P)/2 % | mean abs total error % | scenes changed |")
    print("|---|---|---|---|---|---|")
    for setting in ["defaults", *a.sets]:
        rs = [r for r in rows if r["setting"] == setting]
        rec, pre = np.mean([r["recall"] for r in rs]), np.mean([r["precision"] for r in rs])
        tot = np.mean([abs(r["total"]) for r in rs])
        changed = [
            r
            for r in rs
            if (r["recall"], r["precision"], r["total"])
            != tuple(base[r["scene"]][k] for k in ("recall", "precision", "total"))
        ]
        print(
            f"| {setting} | {100 * rec:.1f} | {100 * pre:.1f} | {100 * (rec + pre) / 2:.2f} | {100 * tot:.2f} "
            f"| {len(changed)} |"
        )
    for setting in a.sets:
        for r in rows:
            b = base[r["scene"]]
            if r["setting"] == setting and (r["recall"], r["precision"]) != (b["recall"], b["precision"]):
                print(
                    f"  {setting} {r['scene']}: recall {100 * b['recall']:.1f} -> {100 * r['recall']:.1f}, "
                    f"precision {100 * b['precision']:.1f} -> {100 * r['precision']:.1f}, "
                    f"total {100 * b['total']:+.1f} -> {100 * r['total']:+.1f} %"
                )


if __name__ == "__main__":
    main()
