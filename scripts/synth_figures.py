"""Render one synthetic scene per shape model and per setting to ``docs/figures/synth-*.png``.

Usage::

    VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow .venv/bin/python scripts/synth_figures.py [--out docs/figures]

Each figure shows the exact surfaces of :func:`laiflow.synth.make_scene`
(before sampling): every leaf in its own colour, stems and sheaths orange,
soil, pots and floors in their own colours; an oblique and a side view and,
for most, a close-up of the largest blade (or of the whorl). The figures are
listed in ``docs/synth.md``.

``--families`` renders instead one figure per scene family (``docs/figures/family-*.png``):
every scene of the family as the cloud a user gets (sampled points, not surfaces), leaves
in their own colours, stems orange, ground and noise in their scanned colours, one panel per
scene (without the scene's random tilt, rotation and scale, so that z is up).
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from laiflow.cloud import PointClass
from laiflow.synth import make_scene
from laiflow.synth.models import SHAPE_MODELS
from laiflow.viz.palette import CLASS_COLORS, instance_colors
from laiflow.viz.render import CameraPreset, offscreen_plotter, place_camera, screenshot

#: (file stem, shape model, setting, make_scene keywords, title, close-up: "leaf" the longest blade, "whorl" the top)
FIGURES = [
    ("synth-today", "today", "soil", dict(layout="exp1", seed=3, stage=10), "today (tune): V10", "leaf"),
    ("synth-arching", "arching", "soil", dict(layout="exp1", seed=3, stage=10), "arching: tips 10-30 cm below", "leaf"),
    ("synth-twisted", "twisted", "soil", dict(layout="exp1", seed=3, stage=10), "twisted: up to a full turn", "leaf"),
    ("synth-ruffled", "ruffled", "soil", dict(layout="exp1", seed=3, stage=10), "ruffled: 3-10 mm, 3-10 cm", "leaf"),
    ("synth-section", "section", "soil", dict(layout="exp1", seed=3, stage=10), "section: asymmetric, curled", "leaf"),
    ("synth-whorl", "whorl", "soil", dict(layout="exp1", seed=3, stage=8), "whorl: rolled, cupped, sheaths", "whorl"),
    ("synth-plants", "plants", "soil", dict(layout="row", n_plants=4, seed=5), "plants: V3-V12, rows 10-25 cm:", None),
    ("synth-varied", "varied", "soil", dict(layout="exp3", seed=11), "varied: every axis:", "leaf"),
    ("synth-pot", "varied", "pot", dict(layout="exp2", seed=6, stage=9), "setting pot (model varied)", None),
    ("synth-plant-only", "varied", "plant_only", dict(layout="exp1", seed=7, stage=10), "setting plant_only", None),
]

VIEWS = (CameraPreset(20.0, -30.0), CameraPreset(0.0, 0.0))
CLOSE_UP = CameraPreset(45.0, 60.0)


def _close_up(scene, focus: str) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mask of the close-up (the largest blade, or the whorl of the tallest plant) and the view direction."""
    surf = scene.surfaces
    if focus == "leaf":
        lid = max(scene.truth["leaves"], key=lambda r: r["area_m2"])["id"]
        sel = surf.leaf_id == lid
        v = surf.vertices[np.unique(surf.triangles[sel])]
        _, _, axes = np.linalg.svd(v - v.mean(0), full_matrices=False)  # along, across, normal
        normal = axes[2] if axes[2][2] >= 0 else -axes[2]
        view = 0.8 * normal + 0.55 * axes[1] + 0.25 * axes[0]  # from above one margin, a little toward the tip
        return sel, view / np.linalg.norm(view)
    pid = int(np.argmax([p["stem_height_m"] for p in scene.truth["plants"]]))
    pl = scene.plants[pid]
    whorl = [lf["id"] for lf in scene.truth["leaves"] if lf["plant_id"] == pid and lf.get("whorl")]
    u = surf.vparam[surf.triangles][:, :, 2].mean(axis=1)
    cen_z = surf.vertices[surf.triangles][:, :, 2].mean(axis=1)
    top = pl.base[2] + pl.stem_height_m
    sel = np.isin(surf.leaf_id, whorl) & (u < 0.45)  # the lower half of the whorl leaves, where they roll
    sel |= (surf.plant_id == pid) & (surf.cls == PointClass.STEM) & (cen_z > top - 0.06)
    return sel, np.array([0.55, -0.35, 0.75]) / np.linalg.norm([0.55, -0.35, 0.75])


def render_surfaces(scene, *, title: str, focus: str | None = None, size: tuple[int, int] = (420, 400)) -> np.ndarray:
    """(H, k W, 3) uint8 image of a scene's exact surfaces: two views and an optional close-up.

    Parameters
    ----------
    scene : SynthScene
    title : str
        Written in the upper left of the first view.
    focus : {"leaf", "whorl"} or None
        Close-up of the largest blade or of the tallest plant's top.
    size : (int, int)
        Size of one view, pixels.
    """
    import pyvista as pv

    surf = scene.surfaces
    color = np.array(surf.color, dtype=float)
    leaf = surf.cls == PointClass.LEAF
    color[leaf] = instance_colors(surf.leaf_id[leaf])
    color[surf.cls == PointClass.STEM] = CLASS_COLORS[PointClass.STEM]
    faces = np.concatenate([np.full((len(surf.triangles), 1), 3), surf.triangles], axis=1).ravel()
    mesh = pv.PolyData(np.ascontiguousarray(surf.vertices), faces)
    mesh.cell_data["rgb"] = (np.clip(color, 0, 1) * 255).astype(np.uint8)
    plant = surf.vertices[np.unique(surf.triangles[surf.cls != PointClass.GROUND])]
    ground = surf.vertices[np.unique(surf.triangles[surf.cls == PointClass.GROUND])]
    if len(ground):  # frame the plants and the ground right around them (pots, not the whole floor)
        lo, hi = plant[:, :2].min(0) - 0.05, plant[:, :2].max(0) + 0.05
        ground = ground[np.all((ground[:, :2] >= lo) & (ground[:, :2] <= hi), axis=1)]
    fit = np.concatenate([plant, ground[:: max(1, len(ground) // 4000)]])
    images = []
    for k, view in enumerate(VIEWS):
        with offscreen_plotter(size) as pl:
            pl.add_mesh(mesh, scalars="rgb", rgb=True, show_scalar_bar=False)
            if k == 0:
                pl.add_text(title, position="upper_left", font_size=8, color="black")
            place_camera(pl, fit, np.array([0.0, 0.0, 1.0]), view)
            images.append(screenshot(pl))
    if focus:
        sel, direction = _close_up(scene, focus)
        part = mesh.extract_cells(np.flatnonzero(sel))
        with offscreen_plotter(size) as pl:
            pl.add_mesh(part, scalars="rgb", rgb=True, show_scalar_bar=False)
            pl.add_text("close-up", position="upper_left", font_size=8, color="black")
            c = np.asarray(part.center)
            pl.camera.focal_point = tuple(c)
            pl.camera.position = tuple(c + direction)
            pl.camera.up = (0.0, 0.0, 1.0) if abs(direction[2]) < 0.95 else (1.0, 0.0, 0.0)
            pl.reset_camera()
            pl.camera.zoom(1.2)
            images.append(screenshot(pl))
    return np.concatenate(images, axis=1)


def render_points(scene, *, title: str, size: tuple[int, int] = (360, 330)) -> np.ndarray:
    """(H, W, 3) uint8 image of a scene's sampled cloud from an oblique view, coloured by its truth."""
    import pyvista as pv

    pts = np.asarray(scene.cloud.points)
    lab = scene.labels
    color = np.asarray(scene.cloud.colors, float) if scene.cloud.colors is not None else np.full((len(pts), 3), 0.5)
    leaf = lab["leaf_id"] >= 0
    color[leaf] = instance_colors(lab["leaf_id"][leaf])
    color[lab["cls"] == PointClass.STEM] = CLASS_COLORS[PointClass.STEM]
    cloud = pv.PolyData(np.ascontiguousarray(pts))
    cloud["rgb"] = (np.clip(color, 0, 1) * 255).astype(np.uint8)
    plant = pts[lab["cls"] != PointClass.GROUND]
    lo, hi = plant[:, :2].min(0) - 0.05, plant[:, :2].max(0) + 0.05
    near = np.all((pts[:, :2] >= lo) & (pts[:, :2] <= hi), axis=1)
    with offscreen_plotter(size) as pl:
        pl.add_mesh(cloud.extract_points(np.flatnonzero(near)), scalars="rgb", rgb=True, point_size=2.0)
        pl.add_text(title, position="upper_left", font_size=7, color="black")
        place_camera(pl, pts[near], np.array([0.0, 0.0, 1.0]), VIEWS[0])
        return screenshot(pl)


def render_family(name: str, *, per_row: int = 4) -> np.ndarray:
    """Every scene of family ``name`` as :func:`render_points` panels, ``per_row`` to a row."""
    from laiflow.synth.families import family_scenes

    panels = []
    for spec in family_scenes(name):
        scene = spec.make(transform=False)
        panels.append(render_points(scene, title=f"{spec.name}: {len(scene.cloud) // 1000} k points"))
    blank = np.full_like(panels[0], 255)
    panels += [blank] * (-len(panels) % per_row)
    rows = [np.concatenate(panels[i : i + per_row], axis=1) for i in range(0, len(panels), per_row)]
    return np.concatenate(rows, axis=0)


def small_png(image: np.ndarray) -> bytes:
    """PNG bytes of an RGB image reduced to a 128-colour palette (keeps the figures small)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--only", nargs="*", help="file stems to render (default: all)")
    ap.add_argument("--families", action="store_true", help="one figure per scene family instead")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    if a.families:
        from laiflow.synth.families import SCENE_FAMILIES

        for name in SCENE_FAMILIES:
            if a.only and f"family-{name}" not in a.only:
                continue
            data = small_png(render_family(name))
            (a.out / f"family-{name}.png").write_bytes(data)
            print(f"family-{name}.png: {len(data) // 1024} kB")
        return 0
    for stem, model, setting, kw, title, focus in FIGURES:
        if a.only and stem not in a.only:
            continue
        scene = make_scene(
            **kw, density=0.05, projected_cell_m=0.01, transform=False, shape=SHAPE_MODELS[model], setting=setting
        )
        if title.endswith(":"):  # the drawn stage and spacing
            t = scene.truth
            title += f" V{t['plants'][0]['stage']}, {100 * t['in_row_spacing_m']:.0f} cm"
        data = small_png(render_surfaces(scene, title=title, focus=focus))
        (a.out / f"{stem}.png").write_bytes(data)
        print(f"{stem}.png: {len(data) // 1024} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
