"""Field plots too large for one scene: a grid of rows generated tile by tile, with exact truth.

:func:`make_scene` frames all its plants with one ring of cameras and meshes every plant at
once, so its cost grows with the plot (200 plants: 217 s and 11.5 GB for 17 k points, the
ring 6 m from the plot's middle). :func:`make_field` places the whole plot's plants first
(:func:`~laiflow.synth.layout.layout_positions`, straight or curved rows), then cuts the rows
into tiles of ``tile_plants`` consecutive plants of every row and makes each tile as its own
scene at those positions (``positions_m``, metric, no random pose), each with its own cameras
around it. The tiles' plant points are kept whole (a leaf reaching into the next tile stays);
each tile keeps the soil and noise points nearer to one of its own plants than to any other
tile's, so the soil is not counted twice. Each tile has its own soil height field: where two
tiles meet the soil may step by about the soil roughness (8 mm by default).

Truth: the plants (global ids, ``base_m`` in the plot's metres), the leaves, the total leaf area
and the plot's planting grid (``plot``: rows x plants per row x row spacing x in-row spacing;
curved rows keep both spacings, so the same area). The projected leaf area is ``None``: the
tiles' own would count twice where neighbouring tiles' leaves overlap in top view.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from laiflow.cloud import Cloud, PointClass
from laiflow.errors import UsageError
from laiflow.synth.layout import IN_ROW_SPACING_M, ROW_SPACING_M, layout_positions, layout_slots
from laiflow.synth.scene import TRUTH_SCHEMA, make_scene

__all__ = ["FieldScene", "make_field"]


@dataclass
class FieldScene:
    """A field plot made of tiles: the cloud in metres (z up, soil near 0), per-row labels and truth.

    Write it with :func:`laiflow.synth.write_scene` (it has the ``cloud``, ``labels`` and ``truth``
    that function writes).
    """

    cloud: Cloud
    labels: dict[str, np.ndarray]
    truth: dict[str, Any]


def make_field(
    *,
    rows: int = 4,
    plants_per_row: int = 50,
    tile_plants: int = 5,
    seed: int = 0,
    stage: int | None = None,
    density: float = 1.0,
    row_bend_m: float = 0.0,
    **scene_kw: Any,
) -> FieldScene:
    """A ``rows`` x ``plants_per_row`` field plot, generated in tiles of ``tile_plants`` plants per row.

    Parameters
    ----------
    rows, plants_per_row : int
        The planting grid (rows ``ROW_SPACING_M`` apart, plants ``IN_ROW_SPACING_M`` apart in a row).
    tile_plants : int
        Consecutive plants of every row in one tile (a tile is ``rows`` x ``tile_plants`` plants).
    seed : int
        Seeds the positions, the field's stage and every tile.
    stage : int, optional
        Growth stage of every plant; None: one drawn from 5-10 for the field.
    density : float
        Each tile's :func:`make_scene` density (its points grow with it, about 170 k per 20-plant tile at 1).
    row_bend_m : float
        Rows as concentric arcs, row 0's sagitta over its length in metres (:mod:`laiflow.synth.layout`).
    **scene_kw
        Passed on to every tile's :func:`make_scene` (not ``layout``, ``transform``, ``shuffle``,
        ``positions_m``).

    Returns
    -------
    FieldScene

    Raises
    ------
    UsageError
        Counts below 1, or a :func:`make_scene` parameter that the tiling sets itself.
    """
    t0 = time.perf_counter()
    fixed = {"layout", "rows", "plants_per_row", "n_plants", "transform", "shuffle", "positions_m", "row_bend_m"}
    if bad := sorted(fixed & set(scene_kw)):
        raise UsageError(f"make_field sets {', '.join(bad)} itself; leave them out")
    if min(rows, plants_per_row, tile_plants) < 1:
        raise UsageError(f"need rows, plants_per_row and tile_plants >= 1, got {rows}, {plants_per_row}, {tile_plants}")
    ss = np.random.SeedSequence(int(seed))
    lay_ss, stage_ss, tile_ss = ss.spawn(3)
    slots = layout_slots("grid", rows=rows, plants_per_row=plants_per_row)
    xy = layout_positions(slots, rng=np.random.default_rng(lay_ss), row_bend_m=row_bend_m)
    if stage is None:
        stage = int(np.random.default_rng(stage_ss).integers(5, 11))
    pos = np.array([j for _, j in slots])
    tile_of = pos // tile_plants
    n_tiles = int(tile_of.max()) + 1
    tile_seeds = tile_ss.generate_state(n_tiles)

    from scipy.spatial import cKDTree

    owner = cKDTree(xy)
    parts: list[np.ndarray] = []
    colours: list[np.ndarray] = []
    labels: dict[str, list[np.ndarray]] = {"cls": [], "leaf_id": [], "plant_id": []}
    plants: list[dict] = []
    leaves: list[dict] = []
    for t in range(n_tiles):
        mine = np.flatnonzero(tile_of == t)  # global plant ids of this tile, row by row
        sc = make_scene(
            layout="grid",
            rows=rows,
            plants_per_row=int(pos[mine].max() - pos[mine].min() + 1),
            seed=int(tile_seeds[t]),
            stage=stage,
            density=density,
            transform=False,
            shuffle=False,
            positions_m=xy[mine],
            **scene_kw,
        )
        p = sc.metric_points()
        cls = np.asarray(sc.labels["cls"])
        loose = (cls == PointClass.GROUND) | (cls == PointClass.NOISE)
        _, nearest = owner.query(p[loose, :2])
        keep = np.ones(len(p), bool)
        keep[np.flatnonzero(loose)[tile_of[nearest] != t]] = False
        leaf_off, plant_map = len(leaves), mine.astype(np.int32)
        lid = np.asarray(sc.labels["leaf_id"])[keep]
        pid = np.asarray(sc.labels["plant_id"])[keep]
        parts.append(p[keep])
        colours.append(sc.cloud.colors[keep] if sc.cloud.colors is not None else np.full((keep.sum(), 3), 0.5))
        labels["cls"].append(cls[keep])
        labels["leaf_id"].append(np.where(lid >= 0, lid + leaf_off, -1).astype(np.int32))
        labels["plant_id"].append(np.where(pid >= 0, plant_map[np.maximum(pid, 0)], -1).astype(np.int32))
        for r in sc.truth["plants"]:
            plants.append({**r, "id": int(plant_map[r["id"]]), "tile": t})
        for r in sc.truth["leaves"]:
            leaves.append({**r, "id": r["id"] + leaf_off, "plant_id": int(plant_map[r["plant_id"]])})
        del sc
    plants.sort(key=lambda r: r["id"])
    perm = np.random.default_rng(ss.spawn(1)[0]).permutation(sum(len(x) for x in parts))
    pts = np.concatenate(parts)[perm]
    cloud = Cloud.from_input(
        pts, colors=np.concatenate(colours)[perm], source=None, meta={"format": "synth", "synth_seed": int(seed)}
    )
    lab = {k: np.concatenate(v)[perm] for k, v in labels.items()}
    total = float(sum(r["area_m2"] for r in leaves))
    ground = rows * plants_per_row * ROW_SPACING_M * IN_ROW_SPACING_M
    truth = {
        "schema": TRUTH_SCHEMA,
        "units": "m",
        "seed": int(seed),
        "params": {
            "generator": "laiflow.synth.field.make_field",
            "rows": rows,
            "plants_per_row": plants_per_row,
            "tile_plants": tile_plants,
            "stage": stage,
            "density": density,
            "row_bend_m": row_bend_m,
            **scene_kw,
        },
        "row_spacing_m": ROW_SPACING_M,
        "in_row_spacing_m": IN_ROW_SPACING_M,
        "scale_units_per_m": 1.0,
        "transform": np.eye(4).tolist(),
        "up": [0.0, 0.0, 1.0],
        "tallest_plant_height_m": max(r["height_m"] for r in plants),
        "total_leaf_area_m2": total,
        "projected_leaf_area_m2": None,
        "lai_ratio": None,
        "plot": {
            "rows": rows,
            "plants_per_row": plants_per_row,
            "n_slots": rows * plants_per_row,
            "ground_area_m2": ground,
            "lai_ground": total / ground,
        },
        "n_points": len(pts),
        "n_tiles": n_tiles,
        "plants": plants,
        "leaves": leaves,
        "setting": "soil",
        "generation_s": time.perf_counter() - t0,
    }
    return FieldScene(cloud=cloud, labels=lab, truth=truth)
