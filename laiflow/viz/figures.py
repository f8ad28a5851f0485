"""3D figures of a run, rendered off-screen with pyvista.

Every function takes a :class:`~laiflow.result.Result` returned by
:func:`laiflow.run` (it needs ``result.flow_data``), returns an (H, W, 3) uint8
RGB image and writes it as PNG when ``save=`` is given. Coordinates are metric
(``cloud.points * scale``); cameras are fixed presets relative to the scene's up
vector and long axis (:func:`laiflow.viz.render.camera_for`), so the same run
always gives the same picture.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import LaiflowError
from laiflow.viz.palette import CLASS_COLORS, CONTEXT_COLOR, KIND_COLORS, KIND_NAMES, instance_colors
from laiflow.viz.render import CameraPreset, draw_legend, offscreen_plotter, place_camera, save_image, screenshot

__all__ = ["cloud_by_class", "lattice_figure", "leaves_by_instance", "skeleton_figure"]

logger = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]
#: Clouds larger than this are drawn from an even subsample (the picture does not change).
MAX_DRAWN_POINTS = 400_000


def _flow(result: Any, what: str) -> Any:
    fd = getattr(result, "flow_data", None)
    if fd is None:
        raise LaiflowError(
            f"{what} needs the Result returned by laiflow.run (a result read from disk has no flow data); "
            "rerun the flow"
        )
    return fd


def _thin(idx: np.ndarray, max_points: int) -> np.ndarray:
    if len(idx) <= max_points:
        return idx
    return idx[np.linspace(0, len(idx) - 1, max_points).astype(np.int64)]


def _point_size(size: tuple[int, int], factor: float = 1.0) -> float:
    return max(1.0, round(factor * 3.0 * size[0] / 1000.0, 1))


def _add_points(
    pl: Any, pts: np.ndarray, colors: np.ndarray | tuple[float, float, float], ps: float, opacity: float = 1.0
) -> None:
    import pyvista as pv

    if len(pts) == 0:
        return
    cloud = pv.PolyData(np.ascontiguousarray(pts, dtype=np.float64))
    if isinstance(colors, np.ndarray) and colors.ndim == 2:
        cloud["rgb"] = np.ascontiguousarray((np.clip(colors, 0, 1) * 255).astype(np.uint8))
        pl.add_mesh(
            cloud,
            scalars="rgb",
            rgb=True,
            point_size=ps,
            lighting=False,
            opacity=opacity,
            style="points",
            show_scalar_bar=False,
        )
    else:
        pl.add_mesh(cloud, color=colors, point_size=ps, lighting=False, opacity=opacity, style="points")


def _finish(
    pl: Any,
    fd: Any,
    fit: np.ndarray,
    preset: str | CameraPreset,
    title: str | None,
    legend: list[tuple[str, tuple[float, float, float]]] | None,
    size: tuple[int, int],
    save: PathLike | None,
) -> np.ndarray:
    if title:
        pl.add_text(title, position="upper_left", font_size=max(8, int(14 * size[0] / 1000)), color="black")
    place_camera(pl, fit, fd.up_vector(), preset)
    img = draw_legend(screenshot(pl), legend or [])
    if save is not None:
        save_image(img, save)
    return img


def _leaf_ids(cloud: Any) -> np.ndarray:
    ids = cloud.leaf_id
    return np.unique(ids[ids >= 0])


def cloud_by_class(
    result: Any,
    *,
    size: tuple[int, int] = (1000, 700),
    preset: str | CameraPreset = "oblique",
    point_size: float | None = None,
    legend: bool = True,
    title: str | None = "points by class",
    save: PathLike | None = None,
) -> np.ndarray:
    """The cloud coloured by point class (ground, stem, leaf, noise, unassigned).

    Parameters
    ----------
    result : Result
        From :func:`laiflow.run`.
    size : (int, int)
        Image width and height, pixels.
    preset : {'oblique', 'side', 'top'} or CameraPreset
    point_size : float, optional
        Pixels; default 3 per 1000 px of width.
    legend : bool
        Draw the class legend (only classes present).
    save : path, optional
        Also write the PNG there.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    fd = _flow(result, "cloud_by_class")
    cloud = result.cloud
    pts = cloud.points * fd.scale_m_per_unit
    idx = _thin(np.arange(len(cloud)), MAX_DRAWN_POINTS)
    lut = np.array([CLASS_COLORS[c] for c in PointClass])
    ps = point_size or _point_size(size)
    present = [c for c in PointClass if (cloud.cls == c).any()]
    with offscreen_plotter(size) as pl:
        _add_points(pl, pts[idx], lut[cloud.cls[idx]], ps)
        counts = {c: int((cloud.cls == c).sum()) for c in present}
        items = [(f"{c.name.lower()} ({counts[c]:,})", CLASS_COLORS[c]) for c in present] if legend else None
        fit = pts[cloud.cls != PointClass.NOISE] if (cloud.cls != PointClass.NOISE).any() else pts
        return _finish(pl, fd, fit, preset, title, items, size, save)


def leaves_by_instance(
    result: Any,
    *,
    size: tuple[int, int] = (1000, 700),
    preset: str | CameraPreset = "oblique",
    point_size: float | None = None,
    labels: bool = True,
    show_context: bool = True,
    title: str | None = "leaves by instance",
    save: PathLike | None = None,
) -> np.ndarray:
    """Leaf points coloured per leaf instance, with each leaf's id at its centroid.

    Stem and unassigned points are drawn in light grey for context (soil and noise
    are left out). Colours come from :func:`laiflow.viz.palette.instance_colors`.

    Parameters
    ----------
    result : Result
    labels : bool
        Write ``leaf_id`` at every leaf's centroid.
    show_context : bool
        Draw the stems and unassigned plant points in grey.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    fd = _flow(result, "leaves_by_instance")
    cloud = result.cloud
    pts = cloud.points * fd.scale_m_per_unit
    ps = point_size or _point_size(size)
    leaf = np.flatnonzero(cloud.leaf_id >= 0)
    ids = _leaf_ids(cloud)
    with offscreen_plotter(size) as pl:
        ctx_rows = np.flatnonzero(np.isin(cloud.cls, [PointClass.STEM, PointClass.UNASSIGNED]) & (cloud.leaf_id < 0))
        if show_context:
            _add_points(pl, pts[_thin(ctx_rows, MAX_DRAWN_POINTS // 4)], CONTEXT_COLOR, ps)
        sel = _thin(leaf, MAX_DRAWN_POINTS)
        lut = np.zeros((int(ids.max()) + 1 if len(ids) else 1, 3))
        lut[ids] = instance_colors(ids)
        _add_points(pl, pts[sel], lut[cloud.leaf_id[sel]], ps)
        if labels and len(ids):
            cent = _centroids(pts[leaf], cloud.leaf_id[leaf], ids)
            pl.add_point_labels(
                cent,
                [str(i) for i in ids],
                font_size=max(8, int(13 * size[0] / 1000)),
                show_points=False,
                shape_opacity=0.75,
                shape_color="white",
                text_color="black",
                always_visible=True,
            )
        fit = pts[np.concatenate([leaf, ctx_rows])] if len(leaf) + len(ctx_rows) else pts
        items = [(f"{len(ids)} leaves (one colour each, id at centroid)", tuple(instance_colors([0])[0]))]
        if show_context and len(ctx_rows):
            items.append(("stem / unassigned", CONTEXT_COLOR))
        return _finish(pl, fd, fit, preset, title, items, size, save)


def _centroids(pts: np.ndarray, lab: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(K, 3) mean of ``pts`` per label in ``ids`` (vectorised)."""
    pos = np.searchsorted(ids, lab)
    sums = np.zeros((len(ids), 3))
    np.add.at(sums, pos, pts)
    return sums / np.bincount(pos, minlength=len(ids))[:, None]


def _polyline(points: np.ndarray) -> Any:
    import pyvista as pv

    return pv.lines_from_points(np.ascontiguousarray(points, dtype=np.float64))


def skeleton_figure(
    result: Any,
    *,
    size: tuple[int, int] = (1000, 700),
    preset: str | CameraPreset = "oblique",
    point_size: float | None = None,
    show_points: bool = True,
    midribs: bool = True,
    title: str | None = "skeleton and SKF midribs",
    save: PathLike | None = None,
) -> np.ndarray:
    """Every cluster's skeleton (edges, nodes by kind) with the SKF midribs as thick lines.

    Nodes: endpoints red, intersections orange, standard nodes blue; edges dark grey;
    midribs in their leaf's instance colour. The plant points are drawn faintly behind.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    import pyvista as pv

    fd = _flow(result, "skeleton_figure")
    if not fd.skeletons:
        raise LaiflowError(
            "skeleton_figure: this run has no skeleton (its flow has no skeleton.* stage); use the paper flow"
        )
    cloud = result.cloud
    pts = cloud.points * fd.scale_m_per_unit
    ps = point_size or _point_size(size)
    plant = np.flatnonzero(np.isin(cloud.cls, [PointClass.STEM, PointClass.LEAF, PointClass.UNASSIGNED]))
    nodes = [cs.skeleton.nodes for cs in fd.skeletons.values()]
    kinds = np.concatenate([cs.skeleton.kind for cs in fd.skeletons.values()])
    offsets = np.cumsum([0] + [len(n) for n in nodes])
    all_nodes = np.concatenate(nodes)
    edges = (
        np.concatenate([cs.skeleton.edges + o for cs, o in zip(fd.skeletons.values(), offsets)])
        if len(all_nodes)
        else np.zeros((0, 2), np.int64)
    )
    with offscreen_plotter(size) as pl:
        if show_points:
            _add_points(pl, pts[_thin(plant, MAX_DRAWN_POINTS // 2)], CONTEXT_COLOR, max(1.0, ps * 0.6), opacity=0.5)
        if len(edges):
            lines = np.hstack([np.full((len(edges), 1), 2), edges]).ravel()
            pl.add_mesh(
                pv.PolyData(all_nodes, lines=lines),
                color=(0.3, 0.3, 0.3),
                line_width=max(1.0, size[0] / 700),
                lighting=False,
            )
        items = []
        for k in (0, 2, 1):
            sel = kinds == k
            if sel.any():
                pl.add_mesh(
                    pv.PolyData(np.ascontiguousarray(all_nodes[sel])),
                    color=KIND_COLORS[k],
                    point_size=ps * (3.0 if k else 1.8),
                    render_points_as_spheres=True,
                    style="points",
                    ambient=0.6,
                    diffuse=0.5,
                    specular=0.0,
                )
                items.append((f"{KIND_NAMES[k]} ({int(sel.sum())})", KIND_COLORS[k]))
        n_mid = 0
        if midribs:
            for lid, lf in sorted(fd.leaves.items()):
                if lf.midrib_m is not None and len(lf.midrib_m) >= 2:
                    pl.add_mesh(
                        _polyline(lf.midrib_m),
                        color=tuple(instance_colors([lid])[0]),
                        line_width=max(2.0, 3 * size[0] / 1000),
                        render_lines_as_tubes=True,
                    )
                    n_mid += 1
            if n_mid:
                items.append((f"SKF midribs ({n_mid}, leaf colours)", tuple(instance_colors([0])[0])))
        items.append(("skeleton edge", (0.3, 0.3, 0.3)))
        fit = np.concatenate([pts[plant], all_nodes]) if len(plant) else all_nodes
        return _finish(pl, fd, fit, preset, title, items, size, save)


def lattice_figure(
    result: Any,
    *,
    size: tuple[int, int] = (1000, 700),
    preset: str | CameraPreset = "oblique",
    point_size: float | None = None,
    title: str | None = "area lattices over their leaf points",
    save: PathLike | None = None,
) -> np.ndarray:
    """Each leaf's area lattice (``Leaf.lattice_m``, of the primary area stage) as a black wireframe over its points.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    import pyvista as pv

    fd = _flow(result, "lattice_figure")
    cloud = result.cloud
    pts = cloud.points * fd.scale_m_per_unit
    ps = point_size or _point_size(size, 0.8)
    leaf = np.flatnonzero(cloud.leaf_id >= 0)
    ids = _leaf_ids(cloud)
    with offscreen_plotter(size) as pl:
        sel = _thin(leaf, MAX_DRAWN_POINTS)
        if len(ids):
            lut = np.zeros((int(ids.max()) + 1, 3))
            lut[ids] = instance_colors(ids)
            _add_points(pl, pts[sel], lut[cloud.leaf_id[sel]], ps)
        n_lat = 0
        for lf in fd.leaves.values():
            lat = lf.lattice_m
            if lat is None or np.ndim(lat) != 3 or min(lat.shape[:2]) < 2:
                continue
            grid = pv.StructuredGrid(*(np.ascontiguousarray(lat[..., k]) for k in range(3)))
            pl.add_mesh(grid, style="wireframe", color="black", line_width=max(1.0, size[0] / 1000), lighting=False)
            n_lat += 1
        items = [
            (f"area lattice ({n_lat})", (0.0, 0.0, 0.0)),
            (f"leaf points ({len(ids)} leaves)", tuple(instance_colors([0])[0])),
        ]
        if n_lat == 0:
            logger.warning(
                "lattice_figure: no leaf has an area lattice (is area.leaf_surface or area.som in the flow?)"
            )
        fit = pts[leaf] if len(leaf) else pts
        return _finish(pl, fd, fit, preset, title, items, size, save)
