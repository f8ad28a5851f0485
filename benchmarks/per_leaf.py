"""Per-leaf time of the leaf-area estimators on the leaves of the 1 M-point benchmark scene.

    python benchmarks/per_leaf.py [--density 5.3] [--seed 0] [--repeat 3] [--leaves N] [--cache PATH]

The scene is ``benchmarks/bench.py``'s 1 M-point one (``make_scene(layout="exp6", seed, density=5.3)``
written as binary PLY); the default ``laiflow`` flow segments it once, and every leaf it finds is then
measured, in this one process, by each estimator as its stage calls it: ``area.leaf_surface`` (whole:
leaf frame fit on every working-set point, outline and lattice; its frame fit and its outline apart;
and the lattice alone on a fitted frame; the whole and the fit also with the frame's surface fitted
on the even subset of docs/method.md's Frame fit subset, ``fit_once(per_knot=FIT_POINTS_PER_KNOT)``,
the stage's ``fit_every_point=false``) and ``area.som`` (the
paper's SOM, exact best-matching units; the same with :func:`reference_batch_som`, the training as
it was before the exact search was compiled, a KD-tree per epoch; and ``search="walk"``). Each leaf's
time is the fastest of ``--repeat`` calls, in CPU seconds of this process (``time.process_time``: on
a machine shared with other jobs the wall clock measures them too; the estimators run on one
thread); the table gives the median and the 90th percentile over the leaves, in ms, and the wall
clock medians beside. The leaves are kept in ``--cache`` (an .npz) so a second run skips the flow.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def reference_batch_som(
    points: np.ndarray,
    init: np.ndarray,
    *,
    iterations: int = 6,
    sigma: tuple[float, float] = (1.0, 0.5),
    local: bool = False,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``laiflow.geometry.area.batch_som.batch_som`` as it was at 37bd063: every epoch's best-matching
    units by a cKDTree query (``local``: walked after the first), the sums by ``numpy.bincount``."""
    from laiflow.geometry.area.batch_som import walk_bmu

    def gauss(n: int, sigma: float) -> np.ndarray:
        i = np.arange(n)
        return np.exp(-0.5 * ((i[:, None] - i[None, :]) / sigma) ** 2)

    def units(pts: np.ndarray, w: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
        r, c, _ = w.shape
        if prev is not None:
            walk_bmu(pts, np.ascontiguousarray(w.reshape(r * c, 3)), r, c, prev)
            return prev
        return cKDTree(w.reshape(r * c, 3)).query(pts)[1].astype(np.int64, copy=False)

    w = np.array(init, dtype=np.float64)
    r, c, _ = w.shape
    k = r * c
    s0, s1 = sigma
    pts = np.ascontiguousarray(points, dtype=np.float64)
    bmu = None if start is None else np.array(start, dtype=np.int64).clip(0, k - 1)
    for e in range(max(int(iterations), 0)):
        sg = s0 * (s1 / s0) ** (e / max(iterations - 1, 1))
        bmu = units(pts, w, bmu if local else None)
        cnt = np.bincount(bmu, minlength=k).reshape(r, c)
        sums = np.stack([np.bincount(bmu, pts[:, d], minlength=k) for d in range(3)], -1).reshape(r, c, 3)
        hr, hc = gauss(r, sg), gauss(c, sg)
        both = np.concatenate([sums, cnt[..., None].astype(float)], axis=-1)
        both = (hr @ both.reshape(r, -1)).reshape(r, c, 4)
        both = np.matmul(hc, both)
        num, den = both[..., :3], both[..., 3]
        ok = den > 1e-12 * den.max()
        w[ok] = num[ok] / den[ok, None]
    return w, units(pts, w, bmu if local else None)


@contextlib.contextmanager
def reference_training() -> Iterator[None]:
    """``area.som`` (``kohonen_area``) trains with :func:`reference_batch_som` inside the block."""
    mod = importlib.import_module("laiflow.geometry.area.kohonen")
    saved = mod.batch_som
    mod.batch_som = reference_batch_som
    try:
        yield
    finally:
        mod.batch_som = saved


def scene_leaves(density: float, seed: int, cache: Path | None) -> list[tuple[int, np.ndarray, np.ndarray | None]]:
    """(leaf id, metric points, midrib) of every leaf the default flow finds on the scene."""
    if cache is not None and cache.exists():
        z = np.load(cache, allow_pickle=True)
        return list(z["leaves"])
    import laiflow
    from laiflow.synth import make_scene, write_scene

    scene = make_scene(layout="exp6", seed=seed, density=density)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "scene.ply")
        write_scene(scene, path)
        res = laiflow.run(path, "laiflow", plant_height=float(scene.truth["tallest_plant_height_m"]), progress=False)
    fd = res.flow_data
    rows = fd.leaf_rows()
    leaves = [(int(lf.id), fd.metric(rows(lf.id)), lf.midrib_m) for lf in fd.leaves.values()]
    print(f"{len(res.cloud):,} points, {len(leaves)} leaves", flush=True)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        arr = np.empty(len(leaves), dtype=object)
        arr[:] = leaves
        np.savez(cache, leaves=arr)
    return leaves


def _fastest(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Fastest of ``repeat`` calls, CPU ms and wall ms."""
    cpu, wall = np.inf, np.inf
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        cpu, wall = min(cpu, time.process_time() - c), min(wall, time.perf_counter() - t)
    return 1000 * cpu, 1000 * wall


def _outline_time(
    pts: np.ndarray, mid: np.ndarray | None, lid: int, repeat: int, per_knot: float | None
) -> tuple[float, float]:
    """Fastest of ``repeat`` outlines of the leaf, each on a frame fitted anew (untimed), CPU and wall ms."""
    from laiflow.geometry.leaf.outline import fit_once

    cpu, wall = np.inf, np.inf
    for _ in range(repeat):
        fit = fit_once(pts, midrib=mid, rng=lid, per_knot=per_knot)
        t, c = time.perf_counter(), time.process_time()
        fit.outline()
        cpu, wall = min(cpu, time.process_time() - c), min(wall, time.perf_counter() - t)
    return 1000 * cpu, 1000 * wall


def main() -> None:
    from laiflow.geometry.area.kohonen import kohonen_area
    from laiflow.geometry.area.som import leaf_surface_area
    from laiflow.geometry.leaf.fit import FIT_POINTS_PER_KNOT
    from laiflow.geometry.leaf.outline import fit_once

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--density", type=float, default=5.3, help="bench.py's 1m size: 5.3")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--leaves", type=int, default=0, help="measure only the first N leaves (0: all)")
    ap.add_argument("--cache", type=Path, default=None)
    a = ap.parse_args()
    leaves = scene_leaves(a.density, a.seed, a.cache)
    if a.leaves:
        leaves = leaves[: a.leaves]
    # warm the compiled kernels so no leaf pays for the compile
    kohonen_area(leaves[0][1])
    leaf_surface_area(leaves[0][1], midrib=leaves[0][2], rng=leaves[0][0])

    def fitted(pts, mid, lid):
        fit = fit_once(pts, midrib=mid, rng=lid)
        fit.outline()
        return fit

    def reference(pts: np.ndarray, lid: int) -> float:
        with reference_training():
            return kohonen_area(pts, rng=lid).area_m2

    names = {
        "ls_whole": "`area.leaf_surface` (leaf frame fit on every working-set point + outline + lattice; the default)",
        "ls_frame": "`area.leaf_surface`: its leaf frame fit (`fit_once`)",
        "ls_outline": "`area.leaf_surface`: its leaf outline on that frame",
        "ls_lattice": "`area.leaf_surface`: the lattice alone on a fitted frame and outline",
        "ls_whole_subset": (
            f"`area.leaf_surface`, frame fit on {FIT_POINTS_PER_KNOT:g} points a knot (`fit_every_point=false`)"
        ),
        "ls_frame_subset": "`area.leaf_surface`: that leaf frame fit (`fit_once(per_knot=FIT_POINTS_PER_KNOT)`)",
        "som_reference": "`area.som`, exact, the KD-tree training before (`reference_batch_som`)",
        "som_exact": "`area.som`, exact (the default)",
        "som_walk": '`area.som`, `search="walk"`',
    }
    cols: dict[str, list[tuple[float, float]]] = {k: [] for k in names}
    worst = 0.0
    rel = []
    sub = FIT_POINTS_PER_KNOT
    for lid, pts, mid in leaves:
        fit = fitted(pts, mid, lid)
        subset = fit_once(pts, midrib=mid, rng=lid, per_knot=sub)
        rel.append(leaf_surface_area(pts, fit=subset).area_m2 / leaf_surface_area(pts, fit=fit).area_m2 - 1)
        cols["ls_whole"].append(_fastest(lambda: leaf_surface_area(pts, midrib=mid, rng=lid), a.repeat))  # noqa: B023
        cols["ls_frame"].append(_fastest(lambda: fit_once(pts, midrib=mid, rng=lid), a.repeat))  # noqa: B023
        cols["ls_outline"].append(_outline_time(pts, mid, lid, a.repeat, None))
        cols["ls_lattice"].append(_fastest(lambda: leaf_surface_area(pts, fit=fit), a.repeat))  # noqa: B023
        cols["ls_whole_subset"].append(
            _fastest(
                lambda: leaf_surface_area(pts, fit=fit_once(pts, midrib=mid, rng=lid, per_knot=sub)),  # noqa: B023
                a.repeat,
            )
        )
        cols["ls_frame_subset"].append(
            _fastest(lambda: fit_once(pts, midrib=mid, rng=lid, per_knot=sub), a.repeat)  # noqa: B023
        )
        cols["som_reference"].append(_fastest(lambda: reference(pts, lid), a.repeat))  # noqa: B023
        cols["som_exact"].append(_fastest(lambda: kohonen_area(pts, rng=lid), a.repeat))  # noqa: B023
        cols["som_walk"].append(_fastest(lambda: kohonen_area(pts, rng=lid, search="walk"), a.repeat))  # noqa: B023
        worst = max(worst, abs(kohonen_area(pts, rng=lid).area_m2 / reference(pts, lid) - 1))
    n = np.array([len(p) for _, p, _ in leaves])
    print(f"{len(leaves)} leaves, {int(np.median(n)):,} points median; fastest of {a.repeat} calls per leaf")
    print("| estimator | CPU median ms | CPU p90 ms | wall median ms |\n|---|---|---|---|")
    for k, v in cols.items():
        cpu, wall = np.array(v).T
        print(f"| {names[k]} | {np.median(cpu):.1f} | {np.percentile(cpu, 90):.1f} | {np.median(wall):.1f} |")
    r = np.abs(rel)
    print(
        "`area.leaf_surface` with the subset fit against the default: relative area difference "
        f"median {np.median(r):.1e}, 90th percentile {np.percentile(r, 90):.1e}, largest {r.max():.1e} "
        f"(mean signed {np.mean(rel):+.1e})"
    )
    print(f"`area.som` exact against the reference: largest relative area difference {worst:.1e}")


if __name__ == "__main__":
    main()
