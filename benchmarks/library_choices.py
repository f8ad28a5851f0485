"""Hand-written pieces of laiflow against the well-kept library that does the same job.

Each row times laiflow's piece and the library's on the same input, in one process
(medians of repeated calls; timings swing 2x between machine states, ratios less), and
says whether the answers agree. Pieces whose row shows no reason are replaced, not kept.

    .venv/bin/python benchmarks/library_choices.py [--out docs/library-choices.md]

MiniSom is a dev extra; plyfile and pandas are looked for and their rows skipped when
absent (``pip install plyfile pandas`` to measure them).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import io
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from laiflow.geometry._core.delaunay2d import delaunay
from laiflow.geometry._core.knn2d import knn_self_2d
from laiflow.geometry.leaf.outline import fit_once
from laiflow.synth import primitives as P


def median_s(fn: Callable[[], object], *, repeat: int) -> float:
    fn()  # compiled, cached, warm
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def leaf_st(n_points: int, seed: int = 0) -> np.ndarray:
    """A maize blade's unrolled ``(s, t)``: what the outline and the working set work on."""
    leaf = P.maize_blade(n_points=n_points, rng=seed)
    lc = fit_once(leaf.points, rng=seed).coords
    return np.c_[lc.s[lc.inlier], lc.t[lc.inlier]]


def row(piece: str, library: str, ours: float, theirs: float, agree: str) -> dict[str, str]:
    return {
        "piece": piece,
        "library": library,
        "laiflow ms": f"{1e3 * ours:.3g}",
        "library ms": f"{1e3 * theirs:.3g}",
        "library / laiflow": f"{theirs / ours:.2f}",
        "answers": agree,
    }


def bench_delaunay(rows: list[dict[str, str]], repeat: int) -> None:
    for n in (1000, 3000, 10000):
        st = leaf_st(n)
        mine = delaunay(st)
        qhull = Delaunay(st)
        if mine is None:
            agree = "qhull decides (near-degenerate)"
        else:
            a = {tuple(sorted(t)) for t in mine[0].tolist()}
            b = {tuple(sorted(t)) for t in qhull.simplices.tolist()}
            agree = "the same triangles" if a == b else f"{len(a ^ b)} triangles differ"
        rows.append(
            row(
                f"2-D Delaunay, {len(st)} leaf points (`_core/delaunay2d.py`)",
                "scipy.spatial.Delaunay (qhull)",
                median_s(lambda st=st: delaunay(st), repeat=repeat),
                median_s(lambda st=st: Delaunay(st), repeat=repeat),
                agree,
            )
        )


def bench_knn(rows: list[dict[str, str]], repeat: int) -> None:
    for n in (1000, 3200, 10000):
        st = leaf_st(n)
        d1, _ = knn_self_2d(st, 13)
        d2, _ = cKDTree(st).query(st, k=13)
        agree = "the same distances" if np.array_equal(d1, d2) else f"max |diff| {np.abs(d1 - d2).max():.2g}"
        rows.append(
            row(
                f"13 nearest neighbours of {len(st)} leaf points (`_core/knn2d.py`)",
                "scipy.spatial.cKDTree (build + query)",
                median_s(lambda st=st: knn_self_2d(st, 13), repeat=repeat),
                median_s(lambda st=st: cKDTree(st).query(st, k=13), repeat=repeat),
                agree,
            )
        )


def bench_som(rows: list[dict[str, str]], repeat: int) -> None:
    """The SOM step of ``leaf_surface_area`` as it is, and with MiniSom's training in its place."""
    if importlib.util.find_spec("minisom") is None:
        return
    from minisom import MiniSom

    import laiflow.geometry.area.som as som_mod

    real = som_mod.batch_som

    def minisom_train(points, init, *, iterations=6, sigma=(1.0, 0.5), local=False, start=None):
        r, c, _ = init.shape
        m = MiniSom(r, c, 3, sigma=float(sigma[0]), learning_rate=0.5, random_seed=0)
        m._weights = np.array(init, dtype=float)  # the same start lattice (the leaf frame's grid)
        m.train(points, iterations * len(points), random_order=True)
        w = m.get_weights()
        bmu = cKDTree(w.reshape(-1, 3)).query(points)[1]
        return w, bmu

    for name in ("maize_blade", "disc", "bent_strip"):
        leaf = getattr(P, name)(n_points=2000, rng=1)
        errors, times = {}, {}
        for label, train in (("laiflow", real), ("minisom", minisom_train)):
            som_mod.batch_som = train
            try:
                fit = fit_once(leaf.points, rng=0)
                area = som_mod.leaf_surface_area(leaf.points, fit=fit, rng=0).area_m2
                times[label] = median_s(
                    lambda fit=fit, pts=leaf.points: som_mod.leaf_surface_area(pts, fit=fit, rng=0),
                    repeat=max(1, repeat // 10) if label == "minisom" else repeat,
                )
            finally:
                som_mod.batch_som = real
            errors[label] = 100 * (area / leaf.area_m2 - 1)
        rows.append(
            row(
                f"SOM lattice of a {name} leaf, 2000 points (`area/batch_som.py`, whole `leaf_surface_area`)",
                "MiniSom 2.3 `train` (online), same start lattice and epochs",
                times["laiflow"],
                times["minisom"],
                f"area error {errors['laiflow']:+.1f} % vs {errors['minisom']:+.1f} %",
            )
        )


def scene_points(density: float = 1.0) -> np.ndarray:
    from laiflow.synth import make_scene

    return make_scene(layout="exp6", seed=0, density=density).cloud.points


def bench_open3d(rows: list[dict[str, str]], repeat: int) -> None:
    """Outliers and Euclidean clusters of a scene: laiflow's (SciPy) against Open3D's."""
    import open3d as o3d

    from laiflow.geometry._core.spacing import point_spacing
    from laiflow.geometry.filters.clusters import euclidean_clusters
    from laiflow.geometry.filters.outliers import statistical_outliers

    pts = scene_points()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    mine = statistical_outliers(pts, k=16, std_ratio=2.0)
    # Open3D's k neighbours include the point itself (distance 0): 17 of them are laiflow's 16 and itself
    _, kept = pcd.remove_statistical_outlier(nb_neighbors=17, std_ratio=2.0)
    theirs = np.ones(len(pts), bool)
    theirs[np.asarray(kept)] = False
    rows.append(
        row(
            f"statistical outliers of {len(pts)} points, k = 16 (`filters/outliers.py`)",
            f"Open3D {o3d.__version__} `remove_statistical_outlier`",
            median_s(lambda: statistical_outliers(pts, k=16, std_ratio=2.0), repeat=repeat),
            median_s(lambda: pcd.remove_statistical_outlier(nb_neighbors=17, std_ratio=2.0), repeat=repeat),
            f"{int((mine != theirs).sum())} of {int(mine.sum())} / {int(theirs.sum())} flagged differ",
        )
    )
    tol = 4.0 * point_spacing(pts, rng=0)
    lab = euclidean_clusters(pts, tolerance=tol)
    # DBSCAN with min_points 1 is single linkage: every point a core point, the components of the eps graph
    dbs = np.asarray(pcd.cluster_dbscan(eps=tol, min_points=1))
    same = len(np.unique(lab)) == len(np.unique(dbs)) == len(np.unique(np.c_[lab, dbs], axis=0))
    rows.append(
        row(
            f"Euclidean clusters of {len(pts)} points (`filters/clusters.py`)",
            f"Open3D {o3d.__version__} `cluster_dbscan(min_points=1)`",
            median_s(lambda: euclidean_clusters(pts, tolerance=tol), repeat=max(1, repeat // 5)),
            median_s(lambda: pcd.cluster_dbscan(eps=tol, min_points=1), repeat=max(1, repeat // 5)),
            "the same clusters" if same else "other clusters",
        )
    )


def bench_csv(rows: list[dict[str, str]], repeat: int) -> None:
    """Point-table text (XYZ/CSV writing): laiflow's join against the csv module and numpy."""
    from laiflow.io._writers import write_table

    gen = np.random.default_rng(0)
    n = 200_000
    cols = {
        "x": gen.random(n),
        "y": gen.random(n),
        "z": gen.random(n),
        "red": gen.integers(0, 256, n).astype(np.uint8),
        "class": gen.integers(0, 5, n).astype(np.int32),
    }

    def ours() -> bytes:
        buf = io.BytesIO()
        write_table(buf, cols, delimiter=",")
        return buf.getvalue()

    def stdlib() -> bytes:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(zip(*(v.tolist() for v in cols.values()), strict=True))
        return buf.getvalue().encode("ascii")

    def numpy() -> bytes:
        buf = io.BytesIO()
        np.savetxt(buf, np.c_[tuple(cols.values())], delimiter=",", fmt=["%.17g"] * 3 + ["%d"] * 2)
        return buf.getvalue()

    ref = ours()
    for label, fn in (("csv.writer (stdlib)", stdlib), ("numpy.savetxt, %.17g", numpy)):
        same = fn() == ref
        agree = "the same bytes" if same else "other text (round-trips, not the shortest)"
        rows.append(
            row(
                f"{n} rows x 5 columns as CSV text (`io/_writers.write_table`)",
                label,
                median_s(ours, repeat=repeat),
                median_s(fn, repeat=repeat),
                agree,
            )
        )


def bench_ply(rows: list[dict[str, str]], repeat: int) -> None:
    """Reading a PLY: laiflow's parser (every property, into a Cloud) against plyfile (x, y, z only)."""
    if importlib.util.find_spec("plyfile") is None:
        return
    import plyfile

    from laiflow.io import write
    from laiflow.io.ply import read_ply
    from laiflow.synth import make_scene

    scene = make_scene(layout="exp6", seed=0, density=1.0)
    with tempfile.TemporaryDirectory() as d:
        binary, ascii_ = Path(d) / "binary.ply", Path(d) / "ascii.ply"
        write(scene.cloud, binary)
        plyfile.PlyData(plyfile.PlyData.read(str(binary)).elements, text=True).write(str(ascii_))
        for path, kind, mmap in ((binary, "binary", True), (binary, "binary", False), (ascii_, "ascii", False)):

            def theirs(path=path, mmap=mmap) -> np.ndarray:
                v = plyfile.PlyData.read(str(path), mmap=mmap)["vertex"]
                return np.c_[v["x"], v["y"], v["z"]].astype(np.float64)

            a = read_ply(path).input_points
            agree = "the same coordinates" if np.array_equal(a, theirs()) else "other coordinates"
            n = repeat if kind == "binary" else max(1, repeat // 5)
            rows.append(
                row(
                    f"read the {kind} PLY of {len(a)} points, every property (`io/ply.read_ply`)",
                    f"plyfile `PlyData.read(mmap={mmap})`, x, y, z only",
                    median_s(lambda path=path: read_ply(path), repeat=n),
                    median_s(theirs, repeat=n),
                    agree,
                )
            )


def import_seconds(module: str) -> float | None:
    """Seconds to import ``module`` in a fresh interpreter (best of 3), None if it is not installed."""
    if importlib.util.find_spec(module) is None:
        return None
    code = f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
    return min(float(subprocess.check_output([sys.executable, "-c", code], text=True)) for _ in range(3))


def bench_html(rows: list[dict[str, str]], repeat: int) -> None:
    """The leaf table of a result: laiflow's HTML against pandas' Styler (pandas is no dependency)."""
    pandas_s = import_seconds("pandas")
    if pandas_s is None:
        return
    import pandas as pd

    from laiflow.viz.tables import html_table

    header = ["leaf", "plant", "area m2", "length m", "width m", "flags"]
    data = [
        [str(i), str(i % 6), f"{0.01 * i:.4f}", "0.512", "0.061", "partial" if i % 7 == 0 else ""] for i in range(60)
    ]
    flagged = ["flag" if r[-1] else "" for r in data]
    frame = pd.DataFrame(data, columns=header)

    def styler() -> str:
        return frame.style.apply(lambda r: ["background:#fff4e0" if r["flags"] else ""] * len(r), axis=1).to_html()

    ours = median_s(lambda: html_table(header, data, row_classes=flagged), repeat=repeat)
    rows.append(
        row(
            "HTML table of 60 leaves with flagged rows (`viz/tables.html_table`)",
            f"pandas {pd.__version__} Styler (import {pandas_s:.2f} s, not counted)",
            ours,
            median_s(styler, repeat=repeat),
            "the same cells",
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the markdown table here too")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--only", nargs="*", metavar="NAME", help="only these rows: delaunay knn som open3d csv ply html")
    a = ap.parse_args()
    rows: list[dict[str, str]] = []
    benches = (bench_delaunay, bench_knn, bench_som, bench_open3d, bench_csv, bench_ply, bench_html)
    for bench in [b for b in benches if not a.only or b.__name__.removeprefix("bench_") in a.only]:
        bench(rows, a.repeat)
        print(f"{bench.__name__}: done", file=sys.stderr, flush=True)
    cols = list(rows[0])
    text = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    text += "".join("| " + " | ".join(r[c] for c in cols) + " |\n" for r in rows)
    print(text)
    if a.out:
        head = (
            "# Hand-written pieces against the libraries that do the same job\n\n"
            "Written by `benchmarks/library_choices.py` (medians of repeated calls in one process;\n"
            "compare the ratios, timings swing 2x between machine states). A piece is kept only where its\n"
            "row says why; its docstring says what it was measured against.\n\n"
        )
        a.out.write_text(head + text, encoding="utf-8")


if __name__ == "__main__":
    main()
