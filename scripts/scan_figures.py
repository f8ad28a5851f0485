"""Render one synthetic scene per scan model to docs/figures/scan-<model>.png.

Left: the whole scene (points coloured by their true leaf; stems, soil grey;
noise red). Right: a close-up looking along the midrib of the scene's largest
leaf at its middle, points within 3 cm of that cross-section (wider when sparse) over the true
blade (light grey), so the slab thickness, ghost surfaces and edge spill
show. Usage::

    VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow .venv/bin/python scripts/scan_figures.py [MODEL ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from laiflow.cloud import PointClass
from laiflow.synth import make_scene
from laiflow.synth.scan import SCAN_MODELS
from laiflow.viz.palette import CLASS_COLORS, instance_colors
from laiflow.viz.render import backend, place_camera, save_image, screenshot

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"
MODELS = ("mvs", "mvs-pose", "mvs-corr", "mvs-field", "phone", "tls", "tls-1")
SEED = 1
SIZE = (1200, 520)


def _colours(labels: dict[str, np.ndarray]) -> np.ndarray:
    col = np.tile(np.array([0.75, 0.75, 0.75]), (len(labels["cls"]), 1))
    col[labels["cls"] == PointClass.GROUND] = CLASS_COLORS[PointClass.GROUND]
    col[labels["cls"] == PointClass.NOISE] = CLASS_COLORS[PointClass.NOISE]
    leaf = labels["leaf_id"] >= 0
    col[leaf] = instance_colors(labels["leaf_id"][leaf])
    return col


def _section(scene) -> tuple[np.ndarray, np.ndarray, int]:
    """Centre (3,) and midrib direction (3,) at the middle of the most visible large leaf; its id."""
    rows = scene.truth["leaves"]
    lid = max(rows, key=lambda r: r["area_m2"] * r["visible_fraction"])["id"]
    s = scene.surfaces
    tri = np.flatnonzero(s.leaf_id == lid)
    cen = s.vertices[s.triangles[tri]].mean(axis=1)
    u = s.vparam[s.triangles[tri], 2].mean(axis=1)
    lat = np.abs(s.vparam[s.triangles[tri], 1].mean(axis=1))
    mid = tri[np.argmin(np.abs(u - 0.5) + lat)]
    a = cen[np.argmin(np.abs(u - 0.45) + lat)]
    b = cen[np.argmin(np.abs(u - 0.55) + lat)]
    return s.vertices[s.triangles[mid]].mean(axis=0), (b - a) / np.linalg.norm(b - a), lid


def render(name: str) -> Path:
    import pyvista as pv

    backend()
    sc = make_scene(layout="exp2", seed=SEED, scan=SCAN_MODELS[name])
    pts = sc.metric_points()
    col = _colours(sc.labels)
    up = np.array([0.0, 0.0, 1.0])
    centre, along, lid = _section(sc)
    pl = pv.Plotter(off_screen=True, window_size=list(SIZE), shape=(1, 2), border=False)
    pl.set_background("white")  # type: ignore[arg-type]
    try:
        pl.subplot(0, 0)
        cloud = pv.PolyData(np.ascontiguousarray(pts))
        cloud["rgb"] = (col * 255).astype(np.uint8)
        pl.add_mesh(cloud, scalars="rgb", rgb=True, point_size=2.0, lighting=False, style="points")
        n_pp = sc.truth.get("scan", {}).get("points_per_plant", [])
        pl.add_text(
            f"scan={name}: {len(pts):,} points, per plant {', '.join(f'{n:,}' for n in n_pp)}",
            position="upper_left",
            font_size=9,
            color="black",
        )
        place_camera(pl, pts[sc.labels["cls"] != PointClass.NOISE], up, "oblique")

        pl.subplot(0, 1)
        s = sc.surfaces
        sel_tri = np.flatnonzero(s.leaf_id == lid)
        faces = np.c_[np.full(len(sel_tri), 3), s.triangles[sel_tri]].ravel()
        section = pv.PolyData(s.vertices, faces).slice(normal=tuple(along), origin=tuple(centre))
        pl.add_mesh(section, color=(0.55, 0.55, 0.55), line_width=3, lighting=False)
        half = 0.015  # a 3 cm slice, widened on sparse clouds until it holds 150 points
        while True:
            near = (np.abs((pts - centre) @ along) < half) & (np.linalg.norm(pts - centre, axis=1) < 0.12)
            if near.sum() >= 150 or half >= 0.05:
                break
            half += 0.005
        if near.any():
            sub = pv.PolyData(np.ascontiguousarray(pts[near]))
            sub["rgb"] = (col[near] * 255).astype(np.uint8)
            pl.add_mesh(sub, scalars="rgb", rgb=True, point_size=4.0, lighting=False, style="points")
        pl.add_text(
            f"{200 * half:.0f} cm slice across leaf {lid}, 12 cm wide view (true blade: grey line)",
            position="upper_left",
            font_size=9,
            color="black",
        )
        pl.camera.focal_point = tuple(centre)
        pl.camera.position = tuple(centre - 0.5 * along)
        pl.camera.up = tuple(up)
        pl.camera.parallel_projection = True
        pl.camera.parallel_scale = 0.06
        img = screenshot(pl)
    finally:
        pl.close()
    return save_image(img, OUT / f"scan-{name}.png")


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    for n in sys.argv[1:] or MODELS:
        p = render(n)
        print(p, p.stat().st_size // 1024, "kB")
