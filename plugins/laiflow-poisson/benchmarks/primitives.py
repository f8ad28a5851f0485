"""Per-leaf area error of the mesh estimators on the analytic primitives.

Run: ``.venv/bin/python plugins/laiflow-poisson/benchmarks/primitives.py [n_seeds]``.
Prints a markdown table: mean and worst relative error over seeds per primitive.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from laiflow.synth import primitives as P
from laiflow_poisson.mesh import ball_pivoting_sheet, poisson_sheet

CASES = {
    "flat strip": lambda r: P.flat_strip(rng=r),
    "disc": lambda r: P.disc(rng=r),
    "bent strip R=0.25": lambda r: P.bent_strip(rng=r),
    "bent strip R=0.1 (>pi)": lambda r: P.bent_strip(radius_m=0.1, rng=r),
    "folded strip 30 deg": lambda r: P.folded_strip(rng=r),
    "holed strip": lambda r: P.holed_strip(rng=r),
    "maize blade": lambda r: P.maize_blade(rng=r),
    "maize blade, 10k points": lambda r: P.maize_blade(n_points=10000, rng=r),
    "flat strip, thick 2 mm": lambda r: P.flat_strip(noise_normal_m=0.002, rng=r),
    "flat strip, thick 4 mm": lambda r: P.flat_strip(noise_normal_m=0.004, n_points=6000, rng=r),
    "maize blade, ray noise 3 mm": lambda r: P.maize_blade(noise_along_rays_m=0.003, rng=r),
}

ESTIMATORS = {
    "poisson (trimmed)": lambda p: poisson_sheet(p).area_m2,
    "poisson untrimmed": lambda p: poisson_sheet(p, trim=False).area_m2,
    "ball pivoting": lambda p: ball_pivoting_sheet(p).area_m2,
}


def main(n_seeds: int = 3) -> None:
    print("| primitive | " + " | ".join(ESTIMATORS) + " |")
    print("|---|" + "---|" * len(ESTIMATORS))
    t0 = time.perf_counter()
    for name, make in CASES.items():
        cells = []
        errs = {k: [] for k in ESTIMATORS}
        for seed in range(n_seeds):
            s = make(seed)
            for k, est in ESTIMATORS.items():
                errs[k].append(est(s.points) / s.area_m2 - 1.0)
        for k in ESTIMATORS:
            e = np.asarray(errs[k]) * 100
            cells.append(f"{e.mean():+.1f} % (worst {e[np.argmax(np.abs(e))]:+.1f} %)")
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\n{n_seeds} seeds, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
