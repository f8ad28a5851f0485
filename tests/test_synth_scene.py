"""Synthetic scenes: determinism, labels, occlusion, transform, truth files, runtime."""

from __future__ import annotations

import json
import time

import numpy as np
import open3d as o3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import laiflow.io
from laiflow.cloud import PointClass
from laiflow.errors import InputError, UsageError
from laiflow.synth import TRUTH_SCHEMA, load_truth, make_scene, truth_paths, write_scene
from laiflow.synth.leaf import LeafParams, leaf_surface, leaf_truth
from laiflow.synth.sampling import RayScene, ring_cameras, sample_views, visible_area
from laiflow.synth.scene import random_rotation
from laiflow.synth.surfaces import Hole, SurfaceBuilder

FAST = dict(density=0.08, projected_cell_m=0.004)


@pytest.fixture(scope="module")
def scene():
    return make_scene(layout="exp2", seed=11, **FAST)


@pytest.fixture(scope="module")
def clean():
    """No noise of any kind, no transform: points lie exactly on the surfaces."""
    return make_scene(
        layout="exp1",
        seed=4,
        density=0.1,
        noise=0.0,
        mismatch=0.0,
        floaters=0.0,
        transform=False,
        projected_cell_m=0.004,
    )


def test_same_seed_same_cloud_other_seed_differs(scene):
    again = make_scene(layout="exp2", seed=11, **FAST)
    other = make_scene(layout="exp2", seed=12, **FAST)
    assert np.array_equal(scene.cloud.points, again.cloud.points)
    assert np.array_equal(scene.cloud.colors, again.cloud.colors)
    assert all(np.array_equal(scene.labels[k], again.labels[k]) for k in scene.labels)
    assert json.dumps(scene.truth) == json.dumps(again.truth)
    assert len(other.cloud) != len(scene.cloud) or not np.allclose(other.cloud.points, scene.cloud.points)
    assert other.truth["total_leaf_area_m2"] != scene.truth["total_leaf_area_m2"]


def test_truth_structure(scene):
    t = scene.truth
    json.dumps(t, allow_nan=False)
    assert t["schema"] == TRUTH_SCHEMA and t["units"] == "m" and t["seed"] == 11
    assert len(t["plants"]) == 2 and t["params"]["layout"] == "exp2"
    ids = [lf["id"] for lf in t["leaves"]]
    assert ids == list(range(len(ids)))
    n = len(scene.cloud)
    assert scene.cloud.source is None and t["n_points"] == n
    for k, dt in (("cls", np.uint8), ("leaf_id", np.int32), ("plant_id", np.int32)):
        assert scene.labels[k].shape == (n,) and scene.labels[k].dtype == dt
    assert np.all(scene.cloud.cls == PointClass.UNASSIGNED)  # the cloud itself is unlabelled
    for p in t["plants"]:
        mine = [lf for lf in t["leaves"] if lf["plant_id"] == p["id"]]
        assert p["n_leaves"] == len(mine) == p["stage"]
        assert p["leaf_area_m2"] == pytest.approx(sum(lf["area_m2"] for lf in mine))
    assert t["total_leaf_area_m2"] == pytest.approx(sum(p["leaf_area_m2"] for p in t["plants"]))
    assert t["projected_leaf_area_m2"] <= t["total_leaf_area_m2"]
    assert t["lai_ratio"] == pytest.approx(t["total_leaf_area_m2"] / t["projected_leaf_area_m2"])
    assert t["tallest_plant_height_m"] == max(p["height_m"] for p in t["plants"])
    counts = np.bincount(scene.labels["leaf_id"][scene.labels["leaf_id"] >= 0], minlength=len(ids))
    assert [lf["n_points"] for lf in t["leaves"]] == counts.tolist()
    lab = scene.labels
    assert np.all((lab["leaf_id"] >= 0) == (lab["cls"] == PointClass.LEAF))
    assert np.all((lab["plant_id"] >= 0) == np.isin(lab["cls"], [PointClass.LEAF, PointClass.STEM]))
    assert set(np.unique(lab["cls"])) == {0, 1, 2, 3}


def test_truth_leaf_areas_match_finer_recomputation(scene):
    leaves = [lp for p in scene.plants for lp in p.leaves]
    for lp, row in zip(leaves, scene.truth["leaves"]):
        fine = leaf_truth(leaf_surface(lp, 720, 96)[0])
        assert row["area_m2"] == pytest.approx(fine["area_m2"], rel=5e-3)
        assert row["midrib_length_m"] == pytest.approx(lp.length_m, rel=1e-3)


def test_exp2_plants_do_not_overlap(scene):
    s = scene.surfaces
    leaf = s.cls == PointClass.LEAF
    xy = [s.vertices[s.triangles[leaf & (s.plant_id == p)].ravel()[::7], :2] for p in (0, 1)]
    d, _ = cKDTree(xy[0]).query(xy[1], distance_upper_bound=0.01, workers=-1)
    assert np.all(np.isinf(d))


def _distance_to_leaf(surf, leaf_id, pts):
    sel = surf.leaf_id == leaf_id
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(
        o3d.core.Tensor(surf.vertices.astype(np.float32)), o3d.core.Tensor(surf.triangles[sel].astype(np.uint32))
    )
    return rs.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()


def test_labels_line_up_with_surfaces(clean, scene):
    lab, pts = clean.labels, clean.cloud.points
    assert clean.truth["transform"] == np.eye(4).tolist()
    for lid in np.unique(lab["leaf_id"][lab["leaf_id"] >= 0])[:4]:
        d = _distance_to_leaf(clean.surfaces, lid, pts[lab["leaf_id"] == lid])
        assert d.max() < 1e-5
    # With noise, leaf points stay within a few sigma of their own leaf (sigma = noise x range).
    m = scene.metric_points()
    lab = scene.labels
    lid = int(np.bincount(lab["leaf_id"][lab["leaf_id"] >= 0]).argmax())
    sel = lab["leaf_id"] == lid
    rng_m = min(np.linalg.norm(m[sel][:, None] - np.array(scene.truth["cameras"]["eyes_m"])[None], axis=2).max(), 4.0)
    d = _distance_to_leaf(scene.surfaces, lid, m[sel])
    assert np.quantile(d, 0.99) < 4 * 0.002 * rng_m
    assert np.median(d) > 1e-4  # the noise is really there


def test_noise_is_far_from_every_surface(scene):
    m = scene.metric_points()
    d, _ = RayScene(scene.surfaces).closest(m)
    noise = scene.labels["cls"] == PointClass.NOISE
    assert noise.sum() >= scene.truth["n_floaters"] // 2
    assert d[noise].min() > 0.01 - 1e-6
    eyes = np.array(scene.truth["cameras"]["eyes_m"])
    far_range = np.linalg.norm(m[:, None] - eyes[None], axis=2).max()
    assert np.quantile(d[~noise], 0.999) < 4 * 0.002 * far_range  # ordinary depth noise only


def test_transform_recorded(scene):
    t = scene.truth
    mat = np.asarray(t["transform"])
    s = t["scale_units_per_m"]
    assert 0.3 <= s <= 5.0
    rot = mat[:3, :3] / s
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12) and np.linalg.det(rot) > 0
    assert np.allclose(t["up"], rot[:, 2])
    assert np.degrees(np.arccos(rot[2, 2])) <= 30.0 + 1e-9
    m = scene.metric_points()
    g = m[scene.labels["cls"] == PointClass.GROUND]
    assert abs(np.median(g[:, 2])) < 0.003 and np.std(g[:, 2]) < 0.02  # soil at z ~ 0, in metres
    for p in t["plants"]:
        pp = m[scene.labels["plant_id"] == p["id"]]
        assert pp[:, 2].max() - p["base_m"][2] == pytest.approx(p["height_m"], abs=0.03)
        stem = m[(scene.labels["plant_id"] == p["id"]) & (scene.labels["cls"] == PointClass.STEM)]
        assert np.allclose(np.median(stem[:, :2], axis=0), p["base_m"][:2], atol=0.02)
    # Ground plane in cloud coordinates: normal . x + offset = 0 (within soil roughness, in units).
    gp = t["ground_plane"]
    gc = scene.cloud.input_points[scene.labels["cls"] == PointClass.GROUND]
    assert abs(np.median(gc @ np.asarray(gp["normal"]) + gp["offset"])) < 0.003 * s


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), max_tilt=st.floats(0.0, 45.0))
def test_random_rotation_is_proper_and_tilt_bounded(seed, max_tilt):
    rot = random_rotation(np.random.default_rng(seed), max_tilt)
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12) and np.linalg.det(rot) == pytest.approx(1.0)
    assert np.degrees(np.arccos(np.clip(rot[2, 2], -1, 1))) <= max_tilt + 1e-6


def _flat(x0, z, length=0.3, width=0.06):
    return LeafParams(
        origin=(x0, 0.0, z),
        theta0_deg=90,
        theta_tip_deg=90,
        length_m=length,
        max_width_m=width,
        fold_deg=0,
        twist_deg=0,
        wave_amp_m=0,
    )


def _two_leaf_views(roof_length: float, holes=()):
    b = SurfaceBuilder()
    b.add_leaf(_flat(0.0, 0.2), leaf_id=0, plant_id=0, color=(0, 1, 0), tip_color=(0, 1, 0))
    if roof_length:  # a wide blade above, hiding (part of) the first one from cameras looking down
        b.add_leaf(
            _flat(-0.25, 0.35, length=roof_length, width=0.6),
            leaf_id=1,
            plant_id=0,
            color=(0, 1, 0),
            tip_color=(0, 1, 0),
        )
    b.holes = list(holes)
    surf = b.build()
    cams = ring_cameras(
        [0.15, 0.0, 0.2], radius_m=0.2, heights_m=(1.2,), n_cameras=8, fov_deg=30, width=120, height=90, rng=0
    )
    rs = RayScene(surf)
    hits = sample_views(rs, cams, noise_m=0.0, mismatch=0.0, rng=0)
    target = surf.leaf_id[hits["tri"]] == 0
    tri = np.flatnonzero(surf.leaf_id == 0)
    cen = surf.vertices[surf.triangles[tri]].mean(axis=1)
    vis = np.average(visible_area(rs, cams, cen), weights=surf.areas()[tri])
    return int(target.sum()), float(vis), hits["points"][target]


def test_occlusion_removes_hidden_points():
    n_alone, vis_alone, _ = _two_leaf_views(0.0)
    n_half, vis_half, pts_half = _two_leaf_views(0.4)
    n_hidden, vis_hidden, _ = _two_leaf_views(0.9)
    assert vis_alone == pytest.approx(1.0) and n_alone > 1000
    assert 0.1 < vis_half < 0.9 and n_half < 0.9 * n_alone
    # the roof (reaching x = 0.15, narrowing to its tip) hides the near end, not the far one
    assert np.mean(pts_half[:, 0] > 0.15) > 0.7
    assert vis_hidden < 0.05 and n_hidden < 0.05 * n_alone


def test_holes_produce_no_points():
    hole = Hole(leaf_id=0, s0=0.15, lat0=0.0, a=0.04, b=0.015, angle=0.0)
    _, _, pts = _two_leaf_views(0.0, holes=[hole])
    # the flat blade lies along +x from the origin: s = x, lat = y
    inside = ((pts[:, 0] - 0.15) / 0.04) ** 2 + (pts[:, 1] / 0.015) ** 2
    assert inside.min() > 0.9
    ring = (inside > 1.1) & (inside < 2.0)
    assert ring.sum() > 20  # points right around the hole


def test_visible_fraction_and_holes_in_truth(clean):
    t = clean.truth
    for lf in t["leaves"]:
        assert 0.0 <= lf["visible_fraction"] <= 1.0 and 0.0 <= lf["hole_fraction"] < 0.6
    assert np.mean([lf["visible_fraction"] for lf in t["leaves"]]) > 0.8


@pytest.mark.parametrize(
    "layout,kw,n",
    [
        ("exp5", {}, 5),
        ("exp6", {}, 6),
        ("grid", dict(rows=1, plants_per_row=2), 2),
        ("exp6", dict(n_plants=1), 1),
    ],
)
def test_layouts_make_the_stated_plants(layout, kw, n):
    sc = make_scene(layout=layout, seed=2, stage=5, density=0.01, projected_cell_m=0.01, **kw)
    assert len(sc.truth["plants"]) == n
    assert set(np.unique(sc.labels["plant_id"][sc.labels["plant_id"] >= 0])) == set(range(n))


def test_stage_options():
    sc = make_scene(layout="exp2", seed=1, stage=[5, 9], density=0.01, projected_cell_m=0.01)
    assert [p["n_leaves"] for p in sc.truth["plants"]] == [5, 9]
    with pytest.raises(UsageError):
        make_scene(layout="exp2", stage=[5, 6, 7])
    with pytest.raises(UsageError):
        make_scene(density=0)


def test_write_and_load_truth(scene, tmp_path):
    path = tmp_path / "plot.ply"
    assert load_truth(path) is None
    paths = write_scene(scene, path)
    assert paths == (path, *truth_paths(path)) and all(p.is_file() for p in paths)
    truth, labels = load_truth(path)
    assert truth == json.loads(json.dumps(scene.truth))
    assert all(np.array_equal(labels[k], scene.labels[k]) for k in ("cls", "leaf_id", "plant_id"))
    back = laiflow.io.read(path)
    assert len(back) == len(scene.cloud)
    assert np.allclose(back.input_points, scene.cloud.input_points, atol=1e-5 * truth["scale_units_per_m"])
    json_path, npz_path = truth_paths(path)
    npz_path.unlink()
    with pytest.raises(InputError):
        load_truth(path)
    json_path.write_text(json.dumps({"schema": "other/9"}))
    with pytest.raises(InputError):
        load_truth(path)


@pytest.mark.slow
def test_default_scene_size_and_runtime():
    t0 = time.process_time()  # CPU seconds: other processes on a busy machine do not count
    sc = make_scene()
    dt = time.process_time() - t0
    assert 150_000 <= len(sc.cloud) <= 300_000
    assert len(sc.truth["plants"]) == 6
    assert dt < 30.0  # ~5 s
    leaf_share = np.mean(sc.labels["cls"] == PointClass.LEAF)
    assert 0.3 < leaf_share < 0.8
    lai = sc.truth["lai_ratio"]
    assert 1.3 < lai < 4.0
