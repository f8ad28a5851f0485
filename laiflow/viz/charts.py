"""2D charts of a run with matplotlib (Agg, no display): occupancy grid, per-plant areas."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from laiflow.cloud import PointClass
from laiflow.errors import LaiflowError
from laiflow.viz.palette import CLASS_COLORS
from laiflow.viz.render import save_image

__all__ = ["match_plants", "occupancy_figure", "plant_bar_chart", "plot_top_view"]

PathLike = str | os.PathLike[str]
TRUTH_COLOR = (0.42, 0.48, 0.62)
EST_COLOR = CLASS_COLORS[PointClass.LEAF]


def _figure(size: tuple[int, int]) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _rgb(fig: Any, save: PathLike | None) -> np.ndarray:
    fig.canvas.draw()
    img = np.ascontiguousarray(np.asarray(fig.canvas.buffer_rgba())[..., :3])
    if save is not None:
        save_image(img, save)
    return img


def occupancy_figure(
    result: Any,
    *,
    size: tuple[int, int] = (1000, 700),
    save: PathLike | None = None,
) -> np.ndarray:
    """The projected occupancy grid of A_PGL (Eq. 7) in soil-plane metres, stem bases marked.

    Axes are the soil plane's ``(u, v)`` measured from the grid's corner
    (:func:`laiflow.geometry.area.projected.plane_basis` of the up vector), in metres, the frame the
    ``projected.occupancy_grid`` stage rasterised in.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from laiflow.geometry.area.projected import plane_basis

    fd: Any = getattr(result, "flow_data", None)
    proj = getattr(fd, "projected", None) or {}
    if "grid" not in proj:
        raise LaiflowError(
            "occupancy_figure: this run has no occupancy grid (no projected.occupancy_grid stage, or no leaf lattice); "
            "use the paper flow"
        )
    grid = np.asarray(proj["grid"], bool)
    u0, v0 = (float(x) for x in proj["origin"])
    cell = float(proj["cell_size_m"])
    h, w = grid.shape
    fig = _figure(size)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(
        grid,
        origin="lower",
        extent=(0.0, w * cell, 0.0, h * cell),
        cmap=ListedColormap([(1, 1, 1), EST_COLOR]),
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )
    basis = plane_basis(fd.up_vector())
    handles = [Patch(color=EST_COLOR, label=f"occupied cell ({cell * 1000:.1f} mm)")]
    bases = [(p.id, np.asarray(p.base_m) @ basis.T) for p in fd.plants.values() if p.base_m is not None]
    if bases:
        uv = np.array([b for _, b in bases]) - (u0, v0)
        ax.plot(uv[:, 0], uv[:, 1], "k^", ms=8, label="stem base")
        for pid, b in bases:
            ax.annotate(f"plant {pid}", b - (u0, v0), textcoords="offset points", xytext=(6, 6), fontsize=9)
        handles.append(ax.lines[-1])
    area = result.data.get("projected_leaf_area_m2")
    ax.set_title(
        f"projected leaf area A_PGL = {area:.4f} m² ({int(grid.sum()):,} cells)"
        if area is not None
        else "projected occupancy grid"
    )
    ax.set_xlabel("u along the soil plane, from the grid corner (m)")
    ax.set_ylabel("v along the soil plane (m)")
    ax.set_aspect("equal")
    ax.legend(handles=handles, loc="upper right", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    return _rgb(fig, save)


def plot_top_view(
    result: Any,
    *,
    size: tuple[int, int] = (1000, 800),
    max_points: int = 200_000,
    save: PathLike | None = None,
) -> np.ndarray:
    """The plot from above: its plant points coloured by plant, the stem bases marked, the rows drawn.

    The first thing a field user looks at: whether every plant of each row was found, one
    colour per plant, and no plant reaching across the row. Axes are the soil plane's
    ``(u, v)`` (:func:`laiflow.geometry.area.projected.plane_basis` of the up vector), metres.
    At most ``max_points`` plant points are drawn (evenly thinned).

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    from laiflow.geometry.area.projected import plane_basis
    from laiflow.viz.palette import instance_colors

    fd: Any = getattr(result, "flow_data", None)
    if fd is None:
        raise LaiflowError("plot_top_view: needs the Result of laiflow.run (its flow data), not one read back")
    basis = plane_basis(fd.up_vector())
    pid = np.asarray(result.cloud.plant_id)
    idx = np.flatnonzero(pid >= 0)
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(np.int64)]
    uv = fd.metric(idx) @ basis.T
    fig = _figure(size)
    ax = fig.add_subplot(1, 1, 1)
    if len(idx):
        ax.scatter(uv[:, 0], uv[:, 1], s=0.5, c=instance_colors(pid[idx]), linewidths=0, rasterized=True)
    bases = {p.id: np.asarray(p.base_m) @ basis.T for p in fd.plants.values() if p.base_m is not None}
    rows = (result.data.get("rows") or {}).get("rows") or []
    for k, row in enumerate(rows):
        line = np.array([bases[i] for i in row["plants"] if i in bases])
        if len(line) > 1:
            ax.plot(line[:, 0], line[:, 1], "-", color="0.35", lw=1, label="row" if k == 0 else None)
    if bases:
        b = np.array(list(bases.values()))
        ax.plot(b[:, 0], b[:, 1], "k^", ms=6, label="stem base")
        for i, p in bases.items():
            ax.annotate(str(i), p, textcoords="offset points", xytext=(4, 4), fontsize=8)
    d = result.data
    lai = d.get("lai_ground")
    title = f"{d.get('n_plants', len(bases))} plants in {len(rows)} row{'s' if len(rows) != 1 else ''}"
    if lai is not None:
        title += f"; LAI per ground area {lai:.2f} on {d['ground_area_m2']:.3g} m² ({d.get('ground_area_source')})"
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("u along the soil plane (m)")
    ax.set_ylabel("v along the soil plane (m)")
    ax.set_aspect("equal")
    if bases:
        ax.legend(loc="upper right", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    return _rgb(fig, save)


def match_plants(result: Any, truth: tuple[dict[str, Any], dict[str, np.ndarray]]) -> dict[int, int]:
    """laiflow plant id -> true plant id, matched by point IoU >= 0.5 of ``plant_id`` labels.

    Parameters
    ----------
    truth : (dict, dict)
        ``laiflow.synth.load_truth(path)``: the truth dict and per-row labels of the file.
    """
    from laiflow.evaluate import match_instances

    _, labels = truth
    t = np.asarray(labels["plant_id"])[result.cloud.row_index]
    m = match_instances(result.cloud.plant_id, t, threshold=0.5)
    return {p: t_ for p, t_, _ in m.pairs}


def plant_bar_chart(
    result: Any,
    *,
    truth: tuple[dict[str, Any], dict[str, np.ndarray]] | None = None,
    size: tuple[int, int] = (1000, 450),
    save: PathLike | None = None,
) -> np.ndarray:
    """Leaf area per plant (m²), with the true area beside each plant when ``truth`` is given.

    Parameters
    ----------
    result : Result
    truth : (dict, dict), optional
        From :func:`laiflow.synth.load_truth`. Plants are matched by point IoU
        (:func:`match_plants`); true plants laiflow missed get a truth bar only.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    plants = sorted(result.data.get("plants", []), key=lambda p: p["id"])
    names = [f"plant {p['id']}" for p in plants]
    est = [p.get("leaf_area_m2") or 0.0 for p in plants]
    true: list[float | None] = [None] * len(plants)
    if truth is not None:
        tplants = {int(p["id"]): float(p["leaf_area_m2"]) for p in truth[0].get("plants", [])}
        pairs = match_plants(result, truth)
        for i, p in enumerate(plants):
            if p["id"] in pairs:
                true[i] = tplants.get(pairs[p["id"]])
                names[i] += f"\n(true {pairs[p['id']]})"
        for tid in sorted(set(tplants) - set(pairs.values())):
            names.append(f"true plant {tid}\n(not found)")
            est.append(0.0)
            true.append(tplants[tid])
    fig = _figure(size)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(names))
    width = 0.4 if truth is not None else 0.6
    shift = width / 2 if truth is not None else 0.0
    bars = ax.bar(x - shift, est, width, color=EST_COLOR, label="laiflow")
    ax.bar_label(bars, labels=[f"{v:.4f}" if v else "" for v in est], fontsize=8, padding=2)
    if truth is not None:
        tv = [v if v is not None else 0.0 for v in true]
        tb = ax.bar(x + shift, tv, width, color=TRUTH_COLOR, label="truth")
        ax.bar_label(tb, labels=[f"{v:.4f}" if v is not None else "" for v in true], fontsize=8, padding=2)
    ax.set_xticks(x, names, fontsize=9)
    pad = (max(len(names), 3) - len(names)) / 2 + 0.7
    ax.set_xlim(-pad, len(names) - 1 + pad)
    ax.set_ylabel("leaf area (m²)")
    ax.set_title("leaf area per plant" + (" against the truth" if truth is not None else ""))
    ax.margins(y=0.15)
    if not names:
        ax.text(0.5, 0.5, "no plants found", ha="center", va="center", transform=ax.transAxes)
    ax.legend(loc="upper right")
    fig.tight_layout()
    return _rgb(fig, save)
