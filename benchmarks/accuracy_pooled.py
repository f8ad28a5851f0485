"""Pool the accuracy pages of several seed sets into one table, written to docs/accuracy-pooled.md.

    python benchmarks/accuracy_pooled.py [docs/accuracy.json docs/accuracy-heldout.json ...]
        [--out docs/accuracy-pooled.md]

Each page of ``benchmarks/accuracy.py`` measures five seeds per experiment, and five seeds move
an experiment's mean total error by about a per cent (one scene's error has a spread of about
2.5 %: the scale of Eq. 8 alone, from a height measured over rough soil, carries 1.5 %). This
puts every seed measured so far side by side: the mean over all of them, its standard error,
and the mean of each set of five, against the same targets. The pages must come from the same
code (re-run them together); a seed present in two pages is an error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from accuracy import TARGETS, pct, targets_text  # noqa: E402

DEFAULT = ["docs/accuracy.json", "docs/accuracy-heldout.json", "docs/accuracy-seeds10-14.json"]


def load(paths: list[str]) -> list[tuple[str, list[dict]]]:
    sets, seen = [], {}
    for p in paths:
        path = Path(p) if Path(p).is_absolute() else REPO / p
        if not path.exists():
            raise SystemExit(f"accuracy_pooled: {p} does not exist; run benchmarks/accuracy.py for it first")
        rows = json.loads(path.read_text())["rows"]
        for r in rows:
            key = (r["layout"], r["seed"])
            if key in seen:
                raise SystemExit(
                    f"accuracy_pooled: {key[0]} seed {key[1]} is in both {seen[key]} and {p}; pool disjoint seed sets"
                )
            seen[key] = p
        sets.append((p, rows))
    return sets


def render(sets: list[tuple[str, list[dict]]], cmd: str) -> str:
    rows = [r for _, rs in sets for r in rs]
    names = [Path(p).with_suffix(".md").name for p, _ in sets]

    def seeds_of(rs: list[dict]) -> str:
        s = sorted({r["seed"] for r in rs})
        return f"{s[0]}–{s[-1]}" if s == list(range(s[0], s[-1] + 1)) else ", ".join(map(str, s))

    L = [
        "# Accuracy over every seed measured",
        "",
        f"Written by `{cmd}` on {time.strftime('%Y-%m-%d')} from {', '.join(f'`{n}`' for n in names)} "
        f"({len(rows)} scenes; seeds {', '.join(seeds_of(rs) for _, rs in sets)}).",
        "",
        "Five seeds move an experiment's mean total error by about a per cent, so this page puts the sets together: "
        "the mean over all seeds (± its standard error), then the mean of each set of five. Same targets as "
        f"`accuracy.md`: {targets_text()}.",
        "",
        "| experiment | scenes | total area error | by seed set | median leaf error | leaf recall | leaf precision "
        "| plants exact | LAI error | scale error | targets |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in sorted({r["layout"] for r in rows}):
        rs = [r for r in rows if r["layout"] == e]
        v = {
            k: np.array([r[k] for r in rs], float)
            for k in (
                "total_area_error",
                "median_leaf_error",
                "leaf_recall",
                "leaf_precision",
                "lai_error",
                "scale_error",
            )
        }
        tot = v["total_area_error"]
        se = float(np.std(tot, ddof=1) / np.sqrt(len(tot))) if len(tot) > 1 else float("nan")
        by_set = " / ".join(
            pct(np.mean([r["total_area_error"] for r in s if r["layout"] == e]))
            for _, s in sets
            if any(r["layout"] == e for r in s)
        )
        exact = sum(r["n_plants"] == r["n_plants_true"] for r in rs)
        m = {k: float(np.nanmean(x)) for k, x in v.items()}
        ok = (
            m["total_area_error"] * 100 <= TARGETS["total"]
            and m["median_leaf_error"] * 100 <= TARGETS["leaf_median"]
            and m["leaf_recall"] * 100 >= TARGETS["recall"]
            and m["leaf_precision"] * 100 >= TARGETS["precision"]
            and exact == len(rs)
            and m["lai_error"] * 100 <= TARGETS["lai"]
            and m["scale_error"] * 100 <= TARGETS["scale"]
        )
        L.append(
            f"| {e} | {len(rs)} | {pct(m['total_area_error'])} ± {pct(se)} | {by_set} "
            f"| {pct(m['median_leaf_error'])} | {pct(m['leaf_recall'])} | {pct(m['leaf_precision'])} "
            f"| {exact}/{len(rs)} | {pct(m['lai_error'])} | "
            f"{pct(m['scale_error'])} | {'met' if ok else '**not met**'} |"
        )
    L += [
        "",
        f"Over all {len(rows)} scenes: total area error mean {pct(np.mean([r['total_area_error'] for r in rows]))}, "
        f"recall {pct(np.mean([r['leaf_recall'] for r in rows]))}, "
        f"precision {pct(np.mean([r['leaf_precision'] for r in rows]))}.",
        "",
    ]
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pages", nargs="*", default=DEFAULT, help="accuracy JSON files of disjoint seed sets")
    ap.add_argument("--out", default="docs/accuracy-pooled.md")
    a = ap.parse_args(argv)
    sets = load(a.pages)
    cmd = "python benchmarks/accuracy_pooled.py" + ("" if a.pages == DEFAULT else " " + " ".join(a.pages))
    if a.out != "docs/accuracy-pooled.md":
        cmd += f" --out {a.out}"
    out = Path(a.out) if Path(a.out).is_absolute() else REPO / a.out
    text = render(sets, cmd)
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text(text)
    tmp.replace(out)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
