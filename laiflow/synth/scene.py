"""Build a synthetic plot: plants, soil, cameras, the sampled cloud and its truth.

See the table in :mod:`laiflow.synth` for every parameter. Every random
choice comes from ``seed`` through independent streams (plants, layout, soil,
holes, cameras, sampling, floaters, colours, transform, then scan, shape and
setting), so changing e.g. ``density``, ``noise`` or ``scan`` keeps the plants
identical. The streams are children of one ``SeedSequence`` keyed by their
index: ``scan``, ``shape`` (the shape model's draws) and ``setting`` (pots)
come after today's, so ``scan=None, shape=None, setting="soil"`` makes
today's scenes bit for bit.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, cast

import numpy as np

from laiflow.cloud import Cloud, PointClass
from laiflow.errors import UsageError
from laiflow.synth.layout import IN_ROW_SPACING_M, ROW_SPACING_M, layout_positions, layout_slots
from laiflow.synth.models import ShapeModel
from laiflow.synth.plant import PlantGeometry, make_plant, plant_reach, sheath_meshes, stem_mesh, tip_drop
from laiflow.synth.pots import PotGeometry, draw_pot, pot_meshes, pot_soil, spread_for_pots, stand_mesh
from laiflow.synth.projected import projected_area
from laiflow.synth.sampling import Camera, RayScene, point_labels, ring_cameras, sample_views, visible_area
from laiflow.synth.scan import ScanModel, ScanRun
from laiflow.synth.soil import make_soil
from laiflow.synth.surfaces import LEAF_NU, LEAF_NV, SurfaceBuilder, SurfaceSet, draw_holes

__all__ = ["TRUTH_SCHEMA", "SynthScene", "frame_cameras", "make_scene"]

logger = logging.getLogger(__name__)

TRUTH_SCHEMA = "laiflow.truth/1"
#: Pixels per camera at density 1 (width x height, 4:3).
BASE_IMAGE = (320, 240)
#: Off-surface points (mismatches, floaters) farther than this from every surface are noise.
NOISE_FAR_M = 0.01
#: Seed streams, spawned in this order from ``seed`` (append new ones: a child's seed depends on its index).
_STREAMS = (
    "plants",
    "layout",
    "soil",
    "holes",
    "cameras",
    "sampling",
    "floaters",
    "colours",
    "transform",
    "scan",
    "shape",
    "setting",
)
SETTINGS = ("soil", "pot", "plant_only")
#: What each setting's plant height (``height_m``) is measured from.
HEIGHT_DEFINITIONS = {
    "soil": "highest point of the plant above the soil surface at the stem foot",
    "pot": "highest point of the plant above the pot's soil surface at the stem foot",
    "plant_only": "highest point of the plant above the stem foot (where it was cut)",
}
#: PotGeometry soil is smoother than a field's: its roughness relative to ``soil_roughness_m``.
POT_SOIL_ROUGHNESS = 0.5


@dataclass
class SynthScene:
    """A synthetic scene.

    Attributes
    ----------
    cloud : Cloud
        The sampled points in cloud units (``source=None``, labels unassigned).
    labels : dict of str to (N,) ndarray
        ``cls`` (uint8), ``leaf_id`` (int32), ``plant_id`` (int32) per cloud row.
    truth : dict
        JSON-able ground truth (schema ``laiflow.truth/1``).
    surfaces : SurfaceSet
        The exact triangulated scene in metres (before the transform).
    cameras : list of Camera
        The virtual cameras (true poses; :class:`~laiflow.synth.scan.Scanner` stations for ``tls``), metres.
    plants : list of PlantGeometry
    camera_index : (N,) ndarray of int32 or None
        Index in ``cameras`` of the camera each cloud row came from (-1: floater).
    """

    cloud: Cloud
    labels: dict[str, np.ndarray]
    truth: dict[str, Any]
    surfaces: SurfaceSet
    cameras: list[Camera]
    plants: list[PlantGeometry]
    camera_index: np.ndarray | None = None

    def metric_points(self) -> np.ndarray:
        """(N, 3) cloud points mapped back to metres (soil at z = 0, z up)."""
        m = np.asarray(self.truth["transform"])
        p = self.cloud.input_points - m[:3, 3]
        return np.linalg.solve(m[:3, :3], p.T).T


def _stages(stage: int | Sequence[int] | None, n: int, rng: np.random.Generator) -> list[int]:
    if stage is None:
        return [int(rng.integers(5, 11))] * n
    if np.ndim(stage) == 0:
        st = [int(cast(int, stage))] * n
    else:
        st = [int(s) for s in stage]  # type: ignore[union-attr]
        if len(st) != n:
            raise UsageError(f"stage has {len(st)} entries but the layout has {n} plants; give one per plant")
    if min(st) < 2 or max(st) > 20:
        raise UsageError(f"stage must be between 2 and 20 (V5-V10 is realistic), got {st}")
    return st


def _place(slots, build, rng, *, layout: str, spacing_m: float | None, row_bend_m: float = 0.0) -> np.ndarray:
    """Horizontal positions; ``exp2`` is shifted along the row until the two plants cannot overlap.

    ``build(base, k)`` makes plant ``k`` standing at ``base``.
    """
    if row_bend_m:
        kw = {} if spacing_m is None else {"spacing_m": spacing_m}
        return layout_positions(slots, rng=rng, row_bend_m=row_bend_m, **kw)
    shift = 0.0
    if layout == "exp2":
        reach = [plant_reach(build(np.zeros(3), k)) for k in range(len(slots))]
        need = sum(reach) + 0.05
        across = ROW_SPACING_M - 0.03
        shift = float(np.sqrt(max(0.0, need**2 - across**2))) + 0.06
    if spacing_m is None:
        return layout_positions(slots, rng=rng, row_shift_m=shift)
    return layout_positions(slots, rng=rng, row_shift_m=shift, spacing_m=spacing_m)


def _plot_truth(slots: list[tuple[int, int]], row_spacing: float, plant_spacing: float, total: float) -> dict:
    """The plot's planting grid and its ground area: every slot (row x position, gaps included) owns one
    row spacing x plant spacing; the LAI per ground area is the total leaf area over that."""
    rows = max(r for r, _ in slots) + 1
    per_row = max(j for _, j in slots) + 1
    area = rows * per_row * row_spacing * plant_spacing
    return {
        "rows": rows,
        "plants_per_row": per_row,
        "n_slots": rows * per_row,
        "ground_area_m2": area,
        "lai_ground": total / area,
    }


def random_rotation(rng: np.random.Generator, max_tilt_deg: float) -> np.ndarray:
    """A random proper rotation: any yaw about z, then a tilt of at most ``max_tilt_deg`` about a horizontal axis.

    Returns
    -------
    (3, 3) ndarray of float
        Orthonormal, determinant 1; it moves z at most ``max_tilt_deg`` degrees.
    """
    yaw = rng.uniform(0.0, 2.0 * np.pi)
    tilt = np.radians(rng.uniform(0.0, max_tilt_deg))
    ax = rng.uniform(0.0, 2.0 * np.pi)
    k = np.array([np.cos(ax), np.sin(ax), 0.0])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    r_tilt = np.eye(3) + np.sin(tilt) * kx + (1 - np.cos(tilt)) * kx @ kx
    r_yaw = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    return r_tilt @ r_yaw


def _colours(
    surf: SurfaceSet, tri: np.ndarray, bary: np.ndarray, shade: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    mix = np.zeros((len(tri), 1))
    leaf = np.flatnonzero(surf.cls[tri] == PointClass.LEAF)
    mix[leaf] = 0.6 * surf.interp_param(tri[leaf], bary[leaf])[:, 2:3] ** 3  # yellower toward the tip
    base = (1.0 - mix) * surf.color[tri] + mix * surf.tip_color[tri]
    grain = np.where(surf.cls[tri] == PointClass.GROUND, 0.06, 0.02)[:, None]
    return np.clip(base * shade[:, None] + rng.normal(0.0, 1.0, base.shape) * grain, 0.0, 1.0)


def _visible_fractions(
    scene: RayScene,
    cameras: list[Camera],
    surf: SurfaceSet,
    areas: np.ndarray,
    leaf_ids: list[int],
    grids: dict[int, tuple[int, int, int]] | None = None,
) -> dict[int, float]:
    """Area share of each leaf seen by a camera, from one sample per 4 x 4 block of quads.

    ``grids`` gives each leaf's ``(first triangle, n_u, n_v)``; leaves not in it have today's grid.
    """
    grids = grids or {}
    pts, w, lid = [], [], []
    for k, leaf in enumerate(leaf_ids):
        first = int(np.flatnonzero(surf.leaf_id == leaf)[0])
        n_u, n_v = grids[leaf][1:] if leaf in grids else (LEAF_NU, LEAF_NV)
        n_quads = n_u * n_v
        tri_a = np.arange(first, first + n_quads)
        quad_area = (areas[tri_a] + areas[tri_a + n_quads]).reshape(n_u // 4, 4, n_v // 4, 4)
        i, j = np.meshgrid(np.arange(2, n_u, 4), np.arange(2, n_v, 4), indexing="ij")
        rep = first + (i * n_v + j).ravel()
        pts.append(surf.vertices[surf.triangles[rep]].mean(axis=1))
        w.append(quad_area.sum(axis=(1, 3)).ravel())
        lid.append(np.full(len(rep), k))
    seen = visible_area(scene, cameras, np.concatenate(pts))
    w_all, lid_all = np.concatenate(w), np.concatenate(lid)
    vis = np.bincount(lid_all, weights=w_all * seen, minlength=len(leaf_ids))
    tot = np.bincount(lid_all, weights=w_all, minlength=len(leaf_ids))
    return {leaf: float(vis[k] / tot[k]) for k, leaf in enumerate(leaf_ids)}


def _build_surfaces(
    plants: list[PlantGeometry],
    ground: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
    *,
    holes: float,
    crng: np.random.Generator,
    hrng: np.random.Generator,
    shaped: bool = False,
    stem_below_m: float = 0.02,
) -> tuple[SurfaceSet, list[dict], list[dict], dict[int, tuple[int, int, int]]]:
    """Mesh ground, stems (and sheaths) and blades (with colours and holes); leaf and plant truth rows.

    ``ground`` holds ``(vertices, triangles, colour)`` meshes, a colour of None
    taking the soil colour. ``shaped`` adds the shape model's truth keys. Also
    returns each leaf's mesh grid ``(first triangle, n_u, n_v)``.
    """
    build = SurfaceBuilder()
    soil_color = np.clip([0.42, 0.32, 0.22] + crng.normal(0, 0.03, 3), 0, 1)
    for verts, tris, color in ground:
        build.add(verts, tris, cls=PointClass.GROUND, color=soil_color if color is None else color)
    leaf_rows: list[dict] = []
    plant_rows: list[dict] = []
    leaf_list = []
    for pid, pl in enumerate(plants):
        stem_color = np.clip([0.55, 0.70, 0.38] + crng.normal(0, 0.03, 3), 0, 1)
        build.add(*stem_mesh(pl, below_m=stem_below_m), cls=PointClass.STEM, plant_id=pid, color=stem_color)
        if pl.sheaths:
            build.add(*sheath_meshes(pl), cls=PointClass.STEM, plant_id=pid, color=stem_color)
        first_leaf = len(leaf_rows)
        for k, lp in enumerate(pl.leaves):
            lid = len(leaf_rows)
            green = np.clip([0.18, 0.42, 0.10] + crng.normal(0, 1, 3) * [0.03, 0.05, 0.02], 0, 1)
            m = build.add_leaf(lp, leaf_id=lid, plant_id=pid, color=green, tip_color=[0.55, 0.58, 0.22])
            row = {"id": lid, "plant_id": pid, **m}
            if shaped:
                rest = pl.resting_on.get(k)
                row.update(
                    kind=lp.kind,
                    whorl=k >= len(pl.leaves) - pl.whorl_leaves,
                    resting_on=None if rest is None else first_leaf + rest,
                    tip_drop_m=tip_drop(lp, 2001)[0],
                )
            leaf_rows.append(row)
            leaf_list.append((lid, lp))
        prow = {"id": pid, "base_m": [float(c) for c in pl.base], "stage": pl.stage, "stem_height_m": pl.stem_height_m}
        if shaped:
            prow.update(stem_diameter_m=2.0 * pl.stem_radius_m, n_whorl_leaves=pl.whorl_leaves)
        plant_rows.append(prow)
    build.holes = draw_holes(leaf_list, fraction=holes, rng=hrng)
    return build.build(), leaf_rows, plant_rows, build.leaf_grids


def frame_cameras(
    surf: SurfaceSet,
    *,
    heights_m: tuple[float, ...],
    distance_m: float,
    n_cameras: int,
    density: float,
    rng: np.random.Generator,
) -> tuple[list[Camera], np.ndarray, np.ndarray]:
    """Ring cameras framing every plant; also the plants' bounding box (2, 3), metres."""
    used = np.zeros(len(surf.vertices), dtype=bool)
    used[surf.triangles[surf.cls != PointClass.GROUND].ravel()] = True
    pv = surf.vertices[used]
    lo, hi = pv.min(0), pv.max(0)
    target = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.4 * hi[2]])
    rho = float(np.linalg.norm(pv - target, axis=1).max())
    radius = float(np.hypot(*(0.5 * (hi[:2] - lo[:2]))) + distance_m)
    dist = float(np.hypot(radius, max(heights_m) - target[2]))
    fov = 2.0 * np.degrees(np.arcsin(min(0.95, 1.1 * rho / dist))) * BASE_IMAGE[0] / BASE_IMAGE[1]
    wpx, hpx = (max(4, round(b * np.sqrt(density))) for b in BASE_IMAGE)
    cams = ring_cameras(
        target,
        radius_m=radius,
        heights_m=tuple(heights_m),
        n_cameras=n_cameras,
        fov_deg=min(fov, 150.0),
        width=wpx,
        height=hpx,
        rng=rng,
    )
    return cams, target, np.stack([lo, hi])


def _fill_truth(
    surf: SurfaceSet,
    scene: RayScene,
    cameras: list[Camera],
    labels: dict[str, np.ndarray],
    leaf_rows: list[dict],
    plant_rows: list[dict],
    grids: dict[int, tuple[int, int, int]] | None = None,
) -> None:
    """Add visibility, holes and point counts to the leaf rows; heights and sums to the plant rows."""
    areas = surf.areas()
    vis = _visible_fractions(scene, cameras, surf, areas, [r["id"] for r in leaf_rows], grids)
    n_leaf_pts = np.bincount(labels["leaf_id"][labels["leaf_id"] >= 0], minlength=len(leaf_rows))
    leaf_tri = surf.cls == PointClass.LEAF
    hole_tri = surf.in_hole(np.flatnonzero(leaf_tri), np.full((int(leaf_tri.sum()), 2), 1.0 / 3.0))
    hole_area = np.bincount(surf.leaf_id[leaf_tri], weights=areas[leaf_tri] * hole_tri, minlength=len(leaf_rows))
    for r in leaf_rows:
        r.update(
            visible_fraction=vis[r["id"]],
            hole_fraction=float(hole_area[r["id"]] / r["area_m2"]),
            n_points=int(n_leaf_pts[r["id"]]),
        )
    for pid, r in enumerate(plant_rows):
        mine = surf.triangles[surf.plant_id == pid]
        r["height_m"] = float(surf.vertices[mine][..., 2].max() - r["base_m"][2])
        r["leaf_area_m2"] = float(sum(lr["area_m2"] for lr in leaf_rows if lr["plant_id"] == pid))
        r["n_leaves"] = sum(1 for lr in leaf_rows if lr["plant_id"] == pid)


def make_scene(
    *,
    layout: str = "exp6",
    n_plants: int | None = None,
    rows: int | None = None,
    plants_per_row: int | None = None,
    seed: int = 0,
    stage: int | Sequence[int] | None = None,
    density: float = 1.0,
    noise: float = 0.002,
    holes: float = 0.3,
    mismatch: float = 0.01,
    floaters: float = 0.003,
    ground_keep: float = 0.12,
    n_cameras: int = 24,
    camera_heights_m: tuple[float, ...] = (0.9, 1.6),
    camera_distance_m: float = 1.2,
    min_cos: float = 0.1,
    fold_deg: float = 15.0,
    wave_amp_m: float = 0.003,
    soil_roughness_m: float = 0.008,
    soil_margin_m: float = 0.3,
    transform: bool = True,
    max_tilt_deg: float = 30.0,
    scale_range: tuple[float, float] = (0.3, 5.0),
    projected_cell_m: float = 0.002,
    shuffle: bool = True,
    scan: ScanModel | None = None,
    shape: ShapeModel | None = None,
    setting: str = "soil",
    row_bend_m: float = 0.0,
    positions_m: np.ndarray | None = None,
) -> SynthScene:
    """Generate a synthetic maize plot sampled like a multi-view-stereo reconstruction.

    Parameters are documented, with defaults and units, in the table of
    :mod:`laiflow.synth`. ``n_plants`` alone (with the default layout) means one
    row of ``n_plants``; with ``layout="grid"`` it fills ``rows`` row by row.
    ``scan`` (a :class:`~laiflow.synth.scan.ScanModel`, e.g. from
    :data:`~laiflow.synth.scan.SCAN_MODELS`) chooses how the scene is scanned;
    None is the ring-camera MVS of the parameters above, exactly as before
    scan models existed. ``row_bend_m`` curves the rows (concentric arcs, see
    :mod:`laiflow.synth.layout`); ``positions_m`` gives the plants' horizontal
    positions instead of the layout's (one per slot, metres: a tile of a larger
    plot, :func:`laiflow.synth.field.make_field`).

    Returns
    -------
    SynthScene

    Raises
    ------
    UsageError
        Unknown layout, inconsistent plant counts, or out-of-range parameters.
    """
    t_start = time.perf_counter()
    # row_bend_m and positions_m are recorded only when used: a default scene's truth stays as it was
    params = {k: v for k, v in locals().items() if k not in ("t_start", "scan", "row_bend_m", "positions_m")}
    if row_bend_m:
        params["row_bend_m"] = float(row_bend_m)
    if n_plants is not None and layout.startswith("exp"):
        layout = "row"
    if (
        density <= 0
        or noise < 0
        or not 0 <= holes <= 1
        or not 0 <= mismatch < 1
        or floaters < 0
        or not 0 <= ground_keep <= 1
    ):
        raise UsageError(
            "need density > 0, noise >= 0, 0 <= holes <= 1, 0 <= mismatch < 1, floaters >= 0, 0 <= ground_keep <= 1"
        )
    if n_cameras < 1:
        raise UsageError(f"n_cameras must be >= 1, got {n_cameras}")
    if setting not in SETTINGS:
        raise UsageError(f"unknown setting {setting!r}; use one of {', '.join(SETTINGS)}")
    if shape is not None and not isinstance(shape, ShapeModel):
        raise UsageError(f"shape must be a ShapeModel (see laiflow.synth.models.SHAPE_MODELS), got {shape!r}")
    params["shape"] = None if shape is None else shape.to_dict()
    if positions_m is not None:
        params["positions_m"] = np.asarray(positions_m, dtype=float).tolist()
    ss = dict(zip(_STREAMS, np.random.SeedSequence(int(seed)).spawn(len(_STREAMS))))
    rngs = {k: np.random.default_rng(v) for k, v in ss.items()}
    slots = layout_slots(layout, n_plants=n_plants, rows=rows, plants_per_row=plants_per_row)
    stages = _stages(stage, len(slots), rngs["plants"])
    plant_seeds = ss["plants"].spawn(len(slots))
    spacing = None
    shape_seeds: list = [None] * len(slots)
    if shape is not None:
        scene_draws = rngs["shape"].random(4)
        if stage is None and shape.stages is not None:
            lo, hi = shape.stages
            stages = [min(hi, lo + int(scene_draws[0] * (hi - lo + 1)))] * len(slots)
        if shape.in_row_spacing_m is not None:
            spacing = float(shape.in_row_spacing_m[0] + np.diff(shape.in_row_spacing_m)[0] * scene_draws[1])
        shape_seeds = ss["shape"].spawn(len(slots))

    def build(base: np.ndarray, k: int) -> PlantGeometry:
        if shape is None:
            return make_plant(base, stage=stages[k], rng=plant_seeds[k], fold_deg=fold_deg, wave_amp_m=wave_amp_m)
        return make_plant(
            base,
            stage=stages[k],
            rng=plant_seeds[k],
            fold_deg=fold_deg,
            wave_amp_m=wave_amp_m,
            model=shape,
            shape_rng=shape_seeds[k],
        )

    if positions_m is None:
        xy = _place(slots, build, rngs["layout"], layout=layout, spacing_m=spacing, row_bend_m=row_bend_m)
    else:
        xy = np.asarray(positions_m, dtype=float)
        if xy.shape != (len(slots), 2):
            raise UsageError(f"positions_m must be ({len(slots)}, 2), one (x, y) in metres per plant; got {xy.shape}")

    # Plants on a soil patch larger than their footprint (biometrics depend on the seed only).
    reach = max(plant_reach(build(np.r_[p, 0.0], k)) for k, p in enumerate(xy))
    pot: PotGeometry | None = None
    ground: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
    if setting == "soil":
        soil = make_soil(
            xy.min(0) - reach - soil_margin_m,
            xy.max(0) + reach + soil_margin_m,
            rng=rngs["soil"],
            roughness_m=soil_roughness_m,
        )
        ground.append((*soil.mesh(), None))
        foot_z = soil.height(xy)
    elif setting == "pot":
        pot = draw_pot(rngs["setting"])
        xy = spread_for_pots(xy, pot)
        foot_z = np.zeros(len(xy))
        for k, p in enumerate(xy):
            sv, st, foot_z[k] = pot_soil(pot, p, rng=rngs["setting"], roughness_m=POT_SOIL_ROUGHNESS * soil_roughness_m)
            ground += [(sv, st, None), (*pot_meshes(pot, p), np.asarray(pot.color))]
        stand = stand_mesh(pot, xy.min(0), xy.max(0), margin_m=reach + soil_margin_m)
        ground.append((*stand, np.asarray(pot.stand_color)))
    else:
        foot_z = np.zeros(len(xy))
    plants = [build(np.r_[p, z], k) for k, (p, z) in enumerate(zip(xy, foot_z))]
    surf, leaf_rows, plant_rows, grids = _build_surfaces(
        plants,
        ground,
        holes=holes,
        crng=rngs["colours"],
        hrng=rngs["holes"],
        shaped=shape is not None,
        stem_below_m=0.0 if setting == "plant_only" else 0.02,
    )
    run = None if scan is None else ScanRun(scan, ss["scan"])
    if run is not None:
        surf.holes = run.holes(surf.holes, list(enumerate(lp for pl in plants for lp in pl.leaves)))
    scene = RayScene(surf)
    cameras, target, (lo, hi) = frame_cameras(
        surf,
        heights_m=tuple(camera_heights_m),
        distance_m=camera_distance_m,
        n_cameras=n_cameras,
        density=density,
        rng=rngs["cameras"],
    )

    if run is None:
        hits = sample_views(
            scene,
            cameras,
            noise_m=noise,
            mismatch=mismatch,
            min_cos=min_cos,
            ground_keep=ground_keep,
            rng=rngs["sampling"],
        )
    else:
        hits, cameras = run.sample(
            scene,
            mvs_cameras=cameras,
            target=target,
            box=np.stack([lo, hi]),
            bases=np.array([pl.base for pl in plants]),
            n_plants=len(plants),
            density=density,
            noise=noise,
            mismatch=mismatch,
            min_cos=min_cos,
            ground_keep=ground_keep,
            mvs_rng=rngs["sampling"],
        )
    frng = rngs["floaters"]
    n_float = round(floaters * len(hits["points"]))
    pts = np.concatenate([hits["points"], frng.uniform(np.r_[lo[:2] - 0.1, 0.02], hi + 0.1, (n_float, 3))])
    tri = np.concatenate([hits["tri"].astype(np.int64), np.zeros(n_float, np.int64)])
    suspect = np.concatenate([hits["mismatch"].astype(bool) | hits.get("edge", False), np.ones(n_float, bool)])
    labels = point_labels(scene, tri, pts, suspect, far_m=NOISE_FAR_M)
    colors = np.concatenate(
        [
            _colours(surf, tri[: len(hits["tri"])], hits["bary"], hits["shade"], rngs["colours"]),
            frng.uniform(0.2, 0.8, (n_float, 1)) * [1.0, 1.0, 0.9],
        ]
    )
    cam_index = np.concatenate([hits["camera"].astype(np.int32), np.full(n_float, -1, np.int32)])
    if shuffle:
        order = np.random.default_rng(ss["sampling"].spawn(1)[0]).permutation(len(pts))
        pts, colors, cam_index = pts[order], colors[order], cam_index[order]
        labels = {k: v[order] for k, v in labels.items()}

    # Metres -> cloud units.
    trng = rngs["transform"]
    if transform:
        rot = random_rotation(trng, max_tilt_deg)
        scale = float(np.exp(trng.uniform(*np.log(scale_range))))
        shift = trng.uniform(-5.0, 5.0, 3)
    else:
        rot, scale, shift = np.eye(3), 1.0, np.zeros(3)
    mat = np.eye(4)
    mat[:3, :3], mat[:3, 3] = scale * rot, shift
    cloud = Cloud.from_input(
        pts @ mat[:3, :3].T + shift,
        colors=colors,
        source=None,
        meta={"format": "synth", "synth_seed": int(seed)},
    )
    up = rot[:, 2]

    _fill_truth(surf, scene, cameras, labels, leaf_rows, plant_rows, grids)
    total = float(sum(r["area_m2"] for r in leaf_rows))
    proj = projected_area(surf.subset(surf.cls == PointClass.LEAF), cell_m=projected_cell_m)
    params.update(
        layout=layout,
        stage=stage if stage is None or np.ndim(stage) == 0 else [int(x) for x in cast(Sequence[int], stage)],
        camera_heights_m=list(camera_heights_m),
        scale_range=list(scale_range),
    )
    truth = {
        "schema": TRUTH_SCHEMA,
        "units": "m",
        "seed": int(seed),
        "params": params,
        "row_spacing_m": ROW_SPACING_M,
        "in_row_spacing_m": IN_ROW_SPACING_M if spacing is None else spacing,
        "scale_units_per_m": scale,
        "transform": mat.tolist(),
        "up": up.tolist(),
        "ground_plane": {"normal": up.tolist(), "offset": float(-up @ shift)},
        "tallest_plant_height_m": max(r["height_m"] for r in plant_rows),
        "total_leaf_area_m2": total,
        "projected_leaf_area_m2": proj,
        "lai_ratio": total / proj if proj > 0 else None,
        "plot": _plot_truth(slots, ROW_SPACING_M, IN_ROW_SPACING_M if spacing is None else spacing, total),
        "n_points": len(pts),
        "n_floaters": n_float,
        "n_mismatches": int(hits["mismatch"].astype(bool).sum()),
        "n_noise": int((labels["cls"] == PointClass.NOISE).sum()),
        "cameras": {
            "eyes_m": [c.eye.tolist() for c in cameras],
            "target_m": target.tolist(),
            "fov_deg": cameras[0].fov_deg,
            "image_px": [cameras[0].width, cameras[0].height],
        },
        "plants": plant_rows,
        "leaves": leaf_rows,
        "setting": setting,
        "height_definition": HEIGHT_DEFINITIONS[setting],
        "shape_model": None if shape is None else shape.name,
    }
    if run is not None and scan is not None:
        params["scan"] = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(scan).items()}
        truth["scan"] = run.truth(labels["plant_id"], len(plants))
    if pot is not None:
        truth["pot"] = pot.to_dict()
    logger.info(
        "synth scene %s seed=%d: %d plants, %d leaves, %d points in %.2f s",
        layout,
        seed,
        len(plants),
        len(leaf_rows),
        len(pts),
        time.perf_counter() - t_start,
    )
    return SynthScene(
        cloud=cloud,
        labels=labels,
        truth=truth,
        surfaces=surf,
        cameras=cameras,
        plants=plants,
        camera_index=cam_index,
    )
