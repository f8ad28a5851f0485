"""What each scan model of laiflow.synth does to a scene, measured on its output.

For each model, one scene (``--layout``, ``--seed``, default parameters
otherwise) is generated and its leaf points (labelled leaf, within 5 cm of
their leaf) are measured against the exact blades: the spread of the signed
distance to the blade (slab), the share lying beyond the blade's margin
(tangential offset over 2 mm), the correlation of the errors of neighbouring
points (true positions within 6 mm; 2 cm for one mvs camera, whose pixels are
~1 cm apart) of one camera and of different cameras.
Prints a Markdown table (docs/synth-scan.md)::

    .venv/bin/python benchmarks/synth_scan.py [--layout exp2] [--seed 3] [MODEL ...]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from laiflow.cloud import PointClass
from laiflow.synth import SCAN_MODELS, make_scene


def leaf_errors(sc) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance, tangential offset, foot point, leaf id and camera of each leaf point (metres)."""
    pts, lab, surf = sc.metric_points(), sc.labels, sc.surfaces
    out = []
    for lid in np.unique(lab["leaf_id"][lab["leaf_id"] >= 0]):
        sel = np.flatnonzero(lab["leaf_id"] == lid)
        rs = o3d.t.geometry.RaycastingScene()
        tri = surf.triangles[surf.leaf_id == lid]
        rs.add_triangles(o3d.core.Tensor(surf.vertices.astype(np.float32)), o3d.core.Tensor(tri.astype(np.uint32)))
        ans = rs.compute_closest_points(o3d.core.Tensor(pts[sel].astype(np.float32)))
        q, n = ans["points"].numpy().astype(float), ans["primitive_normals"].numpy().astype(float)
        v = pts[sel] - q
        s = np.einsum("ij,ij->i", v, n)
        out.append((s, np.linalg.norm(v - s[:, None] * n, axis=1), q, np.full(len(sel), lid), sc.camera_index[sel]))
    s, tang, q, lid, cam = (np.concatenate(c) for c in zip(*out))
    keep = np.abs(s) < 0.05
    return s[keep], tang[keep], q[keep], lid[keep], cam[keep]


def correlation(s, q, lid, cam, *, same: bool, radius: float = 0.006) -> float:
    pairs = cKDTree(q).query_pairs(radius, output_type="ndarray")
    pairs = pairs[(lid[pairs[:, 0]] == lid[pairs[:, 1]]) & ((cam[pairs[:, 0]] == cam[pairs[:, 1]]) == same)]
    if len(pairs) < 100:
        return float("nan")
    return float(np.corrcoef(s[pairs[:, 0]], s[pairs[:, 1]])[0, 1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", default=list(SCAN_MODELS))
    ap.add_argument("--layout", default="exp2")
    ap.add_argument("--seed", type=int, default=3)
    a = ap.parse_args(argv)
    unknown = [m for m in a.models if m not in SCAN_MODELS and m != "none"]
    if unknown:
        ap.error(f"unknown scan model(s) {unknown}; known: none, {', '.join(SCAN_MODELS)}")
    print(f"scene: make_scene(layout={a.layout!r}, seed={a.seed}, scan=SCAN_MODELS[model])\n")
    print(
        "| model | points | per plant | noise share | slab std (mm) | slab 10-90 % (mm) | beyond margin > 2 mm "
        "| corr. same camera | corr. other cameras | time (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in a.models:
        t0 = time.perf_counter()
        sc = make_scene(layout=a.layout, seed=a.seed, scan=None if name == "none" else SCAN_MODELS[name])
        dt = time.perf_counter() - t0
        s, tang, q, lid, cam = leaf_errors(sc)
        pid = sc.labels["plant_id"]
        per = np.bincount(pid[pid >= 0], minlength=len(sc.truth["plants"]))
        thick = np.subtract(*np.quantile(s, [0.9, 0.1]))
        c_same = correlation(
            s, q, lid, cam, same=True, radius=0.02 if name in ("none", "mvs") or name.startswith("mvs-") else 0.006
        )
        c_other = correlation(s, q, lid, cam, same=False)
        noise = float(np.mean(sc.labels["cls"] == PointClass.NOISE))
        print(
            f"| {name} | {len(sc.cloud):,} | {', '.join(f'{n:,}' for n in per)} | {100 * noise:.1f} % "
            f"| {1000 * s.std():.1f} | {1000 * thick:.1f} | {100 * np.mean(tang > 0.002):.1f} % "
            f"| {c_same:.2f} | {c_other:.2f} | {dt:.1f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
