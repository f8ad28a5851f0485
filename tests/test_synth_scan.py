"""Scan models of the synthetic generator: each does what it claims, measured on its output."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from laiflow.cloud import PointClass
from laiflow.errors import UsageError
from laiflow.synth import make_scene
from laiflow.synth.leaf import grid_triangles
from laiflow.synth.sampling import Camera, RayScene, point_labels
from laiflow.synth.scan import SCAN_MODELS, ScanModel, Scanner, sample_phone, sample_tls
from laiflow.synth.surfaces import SurfaceBuilder

#: sha256 (first 16 hex digits) of cloud, colours, labels and truth of ``make_scene(scan=None)`` at the branch
#: point of the scan models (commit 70969e8), density 0.05. Regenerate only by running the same cases at a
#: commit that predates the scan models: the point is that adding them did not change one bit.
BRANCH_POINT = {
    ("exp1", 3, ()): "bc4356590b76fba2",
    ("exp2", 11, ()): "e896cf3d6050c0cf",
    ("exp6", 0, ()): "21533109d365fbd0",
    ("grid", 5, (("plants_per_row", 2), ("rows", 1), ("stage", 6))): "d36cf8d067e13f36",
    ("exp3", 7, (("shuffle", False), ("transform", False))): "fc0a266128e421f7",
}
#: Truth keys added after the branch point (shape models and settings, the plot's rows): not in its digests.
LATER_TRUTH_KEYS = ("setting", "height_definition", "shape_model", "plot")
LATER_PARAMS = ("shape", "setting")
NO_ERRORS = dict(noise=0.0, mismatch=0.0, floaters=0.0, transform=False, shuffle=False, projected_cell_m=0.01)


def _digest(sc) -> str:
    h = hashlib.sha256()
    for a in (sc.cloud.input_points, sc.cloud.colors, *(sc.labels[k] for k in ("cls", "leaf_id", "plant_id"))):
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    truth = {k: v for k, v in sc.truth.items() if k not in LATER_TRUTH_KEYS}
    truth["params"] = {k: v for k, v in truth["params"].items() if k not in LATER_PARAMS}
    h.update(json.dumps(truth, sort_keys=True).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("case", list(BRANCH_POINT))
def test_default_scan_is_bit_for_bit_the_branch_point(case):
    layout, seed, kw = case
    sc = make_scene(layout=layout, seed=seed, density=0.05, projected_cell_m=0.01, **dict(kw))
    assert "scan" not in sc.truth and "scan" not in sc.truth["params"]
    assert _digest(sc) == BRANCH_POINT[case]


def _signed_to_leaf(surf, lid, pts):
    """Signed distance along the normal, tangential offset and foot point of (M, 3) points on leaf ``lid``."""
    rs = o3d.t.geometry.RaycastingScene()
    sel = surf.leaf_id == lid
    rs.add_triangles(
        o3d.core.Tensor(surf.vertices.astype(np.float32)), o3d.core.Tensor(surf.triangles[sel].astype(np.uint32))
    )
    ans = rs.compute_closest_points(o3d.core.Tensor(pts.astype(np.float32)))
    q, n = ans["points"].numpy().astype(float), ans["primitive_normals"].numpy().astype(float)
    v = pts - q
    s = np.einsum("ij,ij->i", v, n)
    return s, np.linalg.norm(v - s[:, None] * n, axis=1), q


def _leaf_errors(sc):
    """Per leaf point (metres, no transform): signed error, foot point, leaf id, camera."""
    p, lab = sc.cloud.points, sc.labels
    out = []
    for lid in np.unique(lab["leaf_id"][lab["leaf_id"] >= 0]):
        sel = np.flatnonzero(lab["leaf_id"] == lid)
        s, _, q = _signed_to_leaf(sc.surfaces, lid, p[sel])
        out.append((s, q, np.full(len(sel), lid), sc.camera_index[sel]))
    return [np.concatenate(c) for c in zip(*out)]


def _neighbour_correlation(sc, *, same_camera: bool, radius=0.006) -> float:
    """Correlation of the signed errors of two points of one leaf whose true positions are within ``radius``."""
    s, q, lid, cam = _leaf_errors(sc)
    pairs = cKDTree(q).query_pairs(radius, output_type="ndarray")
    pairs = pairs[lid[pairs[:, 0]] == lid[pairs[:, 1]]]
    pairs = pairs[(cam[pairs[:, 0]] == cam[pairs[:, 1]]) == same_camera]
    pairs = pairs[(np.abs(s[pairs]) < 0.04).all(axis=1)]
    assert len(pairs) > 300
    return float(np.corrcoef(s[pairs[:, 0]], s[pairs[:, 1]])[0, 1])


@pytest.fixture(scope="module")
def mvs_pair():
    kw = dict(layout="exp2", seed=11, density=0.05, projected_cell_m=0.01)
    return make_scene(**kw), make_scene(**kw, scan=SCAN_MODELS["mvs"])


def test_mvs_model_is_the_default_plus_a_record(mvs_pair):
    none, mvs = mvs_pair
    assert np.array_equal(none.cloud.input_points, mvs.cloud.input_points)
    assert np.array_equal(none.cloud.colors, mvs.cloud.colors)
    assert all(np.array_equal(none.labels[k], mvs.labels[k]) for k in none.labels)
    t = json.loads(json.dumps(mvs.truth, allow_nan=False))
    rec, params = t.pop("scan"), t["params"].pop("scan")
    assert t == json.loads(json.dumps(none.truth))
    assert rec["name"] == "mvs" and rec["kind"] == "mvs" and params["kind"] == "mvs"
    n_plants = len(t["plants"])
    assert (
        rec["points_per_plant"]
        == np.bincount(mvs.labels["plant_id"][mvs.labels["plant_id"] >= 0], minlength=n_plants).tolist()
    )


def test_scan_model_ranges_are_checked_and_drawn_inside():
    with pytest.raises(UsageError, match="scan kind"):
        ScanModel("lidar")
    with pytest.raises(UsageError, match="lo <= hi"):
        ScanModel("phone", fatten_m=(0.005, 0.002))
    with pytest.raises(UsageError, match="negative"):
        ScanModel("mvs", pose_shift_m=(-0.001, 0.0))
    with pytest.raises(UsageError, match=">= 1"):
        ScanModel("mvs", density_ratio=(0.5, 2.0))
    rng = np.random.default_rng(0)
    for name, model in SCAN_MODELS.items():
        assert model.kind in name
        for _ in range(20):
            drawn = model.draw(rng)
            assert set(drawn) <= set(model.fields_for_kind())
            for k, v in drawn.items():
                lo, hi = getattr(model, k)
                assert lo <= v <= hi, (name, k, v)
                if k in ("loops", "cameras_per_loop", "stations"):
                    assert isinstance(v, int)
    fixed = SCAN_MODELS["mvs-pose-5mm"].draw(rng)
    assert fixed["pose_shift_m"] == 0.005 and fixed["pose_rot_deg"] == 0.5
    assert {SCAN_MODELS["tls-1"].draw(rng)["stations"] for _ in range(10)} == {1}
    assert {SCAN_MODELS["tls"].draw(rng)["stations"] for _ in range(60)} == {1, 2, 3}


def test_pose_error_moves_each_cameras_points_rigidly_by_the_drawn_amount():
    model = replace(SCAN_MODELS["mvs-pose"], pose_shift_m=(0.004, 0.004), pose_rot_deg=(0.4, 0.4))
    sc = make_scene(layout="exp1", seed=5, stage=5, density=0.05, scan=model, **NO_ERRORS)
    rs = RayScene(sc.surfaces)
    pts, cams = sc.cloud.points, sc.truth["scan"]["cameras"]
    assert len(cams) == 24
    shifts = np.array([c["pose_shift_m"] for c in cams])
    rots = np.array([c["pose_rot_deg"] for c in cams])
    assert np.linalg.norm(shifts, axis=1).max() <= 0.004 + 1e-12 and np.linalg.norm(shifts, axis=1).mean() > 0.002
    assert np.linalg.norm(rots, axis=1).max() <= 0.4 + 1e-9 and np.linalg.norm(rots, axis=1).mean() > 0.2
    for c, rec in enumerate(cams):
        sel = sc.camera_index == c
        eye = np.asarray(rec["eye_m"])
        rot = Rotation.from_rotvec(np.radians(rec["pose_rot_deg"])).as_matrix()
        back = eye + (pts[sel] - eye - shifts[c]) @ rot  # the inverse rigid motion
        d_back, _ = rs.closest(back)
        d_fwd, _ = rs.closest(pts[sel])
        assert np.quantile(d_back, 0.99) < 2e-5  # undone exactly (float32 ray casting)
        assert np.median(d_fwd) > 5e-4  # really moved: several mm at 1.3-2 m
        # by no more than the shift plus the rotation's arc at the point's range
        reach = np.linalg.norm(shifts[c]) + np.radians(np.linalg.norm(rots[c])) * np.linalg.norm(back - eye, axis=1)
        assert np.all(np.linalg.norm(pts[sel] - back, axis=1) <= reach + 1e-9)


def test_density_and_noise_fields_vary_smoothly_across_the_scene():
    kw = dict(layout="exp2", seed=4, stage=6, density=0.1, **{**NO_ERRORS, "noise": 0.003})
    base = make_scene(**kw, scan=SCAN_MODELS["mvs"])
    clean = make_scene(**{**kw, "noise": 0.0}, scan=SCAN_MODELS["mvs"])  # same rays: the noise-free hits
    noisy = make_scene(**kw, scan=replace(SCAN_MODELS["mvs"], noise_ratio=(4.0, 4.0), field_length_m=(0.3, 0.3)))
    sparse = make_scene(**kw, scan=replace(SCAN_MODELS["mvs"], density_ratio=(4.0, 4.0), field_length_m=(0.3, 0.3)))
    s = clean.cloud.points
    ratio = np.linalg.norm(noisy.cloud.points - s, axis=1) / np.linalg.norm(base.cloud.points - s, axis=1)
    assert ratio.min() >= 0.5 - 1e-6 and ratio.max() <= 2.0 + 1e-6  # 4 ** (u - 1/2), u in [0, 1]
    assert np.quantile(ratio, 0.95) / np.quantile(ratio, 0.05) > 1.8
    # smooth: points within 2 cm have nearly the same multiplier
    d, j = cKDTree(s).query(s, k=2)
    near = d[:, 1] < 0.02
    assert np.median(np.abs(np.log(ratio[near] / ratio[j[near, 1]]))) < 0.05
    # density: each leaf keeps 1/4 to all of its points, unevenly across the scene
    n0 = np.array([lf["n_points"] for lf in base.truth["leaves"]])
    n1 = np.array([lf["n_points"] for lf in sparse.truth["leaves"]])
    big = n0 > 200
    share = n1[big] / n0[big]
    assert share.min() > 0.25 * 0.8 and share.max() < 1.05 and share.max() / share.min() > 1.5
    assert base.truth["total_leaf_area_m2"] == sparse.truth["total_leaf_area_m2"]


@pytest.fixture(scope="module")
def phone():
    """One phone scene (no pose error, so that the slab is the depth error alone) and its mvs twin."""
    model = replace(
        SCAN_MODELS["phone"], pose_shift_m=(0.0, 0.0), pose_rot_deg=(0.0, 0.0), depth_sigma_m=(0.006, 0.006)
    )
    kw = dict(layout="exp1", seed=2, stage=6, transform=False, mismatch=0.0, floaters=0.0, projected_cell_m=0.004)
    return make_scene(**kw, scan=model, density=0.6), make_scene(**kw, density=0.3)


def test_phone_truth_is_the_surfaces_and_records_the_scan(phone):
    ph, mvs = phone
    t = ph.truth
    json.dumps(t, allow_nan=False)
    for key in ("total_leaf_area_m2", "projected_leaf_area_m2", "tallest_plant_height_m"):
        assert t[key] == mvs.truth[key]
    for a, b in zip(t["leaves"], mvs.truth["leaves"]):
        assert a["area_m2"] == b["area_m2"] and a["midrib_length_m"] == b["midrib_length_m"]
    rec = t["scan"]
    assert rec["kind"] == "phone" and rec["drawn"]["depth_sigma_m"] == 0.006
    assert len(rec["cameras"]) == len(ph.cameras) == rec["drawn"]["loops"] * rec["drawn"]["cameras_per_loop"]
    # larger and more frequent textureless holes than the default
    assert rec["n_extra_holes"] > 0
    assert sum(lf["hole_fraction"] for lf in t["leaves"]) > sum(lf["hole_fraction"] for lf in mvs.truth["leaves"])


def test_phone_points_per_plant_follow_the_drawn_target(phone):
    ph, _ = phone
    rec = ph.truth["scan"]
    target = rec["drawn"]["points_per_plant"]
    assert 2000 <= target <= 30000
    assert 0.8 * 0.6 * target <= np.mean(rec["points_per_plant"]) <= 1.05 * 0.6 * target  # density 0.6
    rec = make_scene(layout="exp1", seed=0, stage=5, density=0.2, scan=SCAN_MODELS["phone"], projected_cell_m=0.01)
    rec = rec.truth["scan"]
    assert 0.75 <= rec["points_per_plant"][0] / (0.2 * rec["drawn"]["points_per_plant"]) <= 1.05


def test_phone_surfaces_are_slabs_of_correlated_error(phone):
    ph, mvs = phone
    s, *_ = _leaf_errors(ph)
    s = s[np.abs(s) < 0.05]
    # error along the rays, sigma 6 mm x the noise field; across the blade ~0.4-1 sigma (oblique views)
    assert 0.4 * 0.006 < s.std() < 1.0 * 0.006
    thick = np.subtract(*np.quantile(s, [0.9, 0.1]))
    assert 0.005 < thick < 0.02
    # one camera's neighbouring points share their error; different cameras' do not
    assert _neighbour_correlation(ph, same_camera=True) > 0.6
    assert abs(_neighbour_correlation(ph, same_camera=False)) < 0.15
    assert abs(_neighbour_correlation(mvs, same_camera=True, radius=0.02)) < 0.15  # mvs pixels are ~1.4 cm apart


def _plates(*plates, soil=True):
    """Flat rectangles ``(x0, x1, y0, y1, z)`` as leaves 0, 1, ... (plant 0) over a soil plane at z = 0."""
    b = SurfaceBuilder()
    if soil:
        g = np.stack(np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 21), indexing="ij"), -1).reshape(-1, 2)
        b.add(np.c_[g, np.zeros(len(g))], grid_triangles(20, 20), cls=PointClass.GROUND)
    for i, (x0, x1, y0, y1, z) in enumerate(plates):
        g = np.stack(np.meshgrid(np.linspace(x0, x1, 11), np.linspace(y0, y1, 11), indexing="ij"), -1).reshape(-1, 2)
        b.add(np.c_[g, np.full(len(g), z)], grid_triangles(10, 10), cls=PointClass.LEAF, leaf_id=i, plant_id=0)
    return RayScene(b.build())


def _down_camera(width=240):
    """Looking straight down from 0.9 m at the plates (z = 0.2): 1 mm pixels at the plates."""
    fov = 2 * np.degrees(np.arctan(0.5 * width * 0.001 / 0.7))
    return Camera(
        eye=np.array([0.0, 0.0, 0.9]), target=np.array([0.0, 0.0, 0.2]), fov_deg=fov, width=width, height=width
    )


def _phone(scene, fatten_m, edge_mix=0.0):
    kw = dict(noise_m=0.0, mismatch=0.0, min_cos=0.1, ground_keep=1.0, edge_mix=edge_mix, rng=1)
    return sample_phone(scene, [_down_camera()], fatten_m=fatten_m, **kw)


def test_phone_fattens_margins_and_bridges_narrow_gaps():
    gap = 0.006
    scene = _plates((-0.08, 0.08, -0.05, -gap / 2, 0.2), (-0.08, 0.08, gap / 2, 0.05, 0.2))
    for fatten in (0.0, 0.004):
        h = _phone(scene, fatten)
        p = h["points"]
        high = np.abs(p[:, 2] - 0.2) < 2e-4  # at the plates' depth (fronto-parallel)
        outer = high & (np.abs(p[:, 1]) > 0.05)
        in_gap = high & (np.abs(p[:, 1]) < gap / 2 - 5e-4)
        if fatten == 0:
            assert not outer.any() and not in_gap.any() and not h["edge"].any()
            continue
        # points spill beyond the outer margins by up to the fattening (+ 1 px), not farther
        spill = np.abs(p[outer, 1]) - 0.05
        assert outer.sum() > 100 and spill.max() < fatten + 0.0015 and np.median(spill) > 0.001
        assert np.all(h["edge"][outer])
        # the 6 mm gap is bridged across (gap < 2 x fattening) ...
        assert in_gap.sum() > 0.8 * 160 * (gap - 1e-3) / 0.001
        # ... and the bridge points take the nearest leaf's label (1 cm rule of mismatches)
        lab = point_labels(scene, h["tri"], p, h["edge"] | h["mismatch"])
        sel = in_gap & (np.abs(p[:, 1]) > 1e-3)
        assert np.all(lab["leaf_id"][sel] == (p[sel, 1] > 0).astype(int))
    wide = _plates((-0.08, 0.08, -0.05, -0.015, 0.2), (-0.08, 0.08, 0.015, 0.05, 0.2))
    p = _phone(wide, 0.004)["points"]
    assert not (np.abs(p[:, 1]) < 0.008)[np.abs(p[:, 2] - 0.2) < 0.01].any()  # a 3 cm gap stays open
    # mixed pixels: depths between the leaf and the soil at the silhouette
    h = _phone(scene, 0.004, edge_mix=1.0)
    mid = (h["points"][:, 2] > 0.01) & (h["points"][:, 2] < 0.19)
    assert mid.sum() > 100 and np.all(h["edge"][mid])


def _tls(scene, stations, sigma=0.0, edge_mix=0.0):
    kw = dict(beam_m=0.004, edge_mix=edge_mix, min_cos=0.1, ground_keep=1.0, rng=2)
    return sample_tls(scene, stations, range_sigma_m=sigma, **kw)


def _station(azimuths_deg=(180.0,), step=0.1):
    """Level scanners 1.5 m from the origin at 0.5 m height, looking at it (+-30 deg, +-20 deg)."""
    out = []
    for az in np.radians(azimuths_deg):
        eye = np.array([1.5 * np.cos(az), 1.5 * np.sin(az), 0.5])
        look = np.degrees(np.arctan2(-eye[1], -eye[0]))
        kw = dict(fov_deg=60.0, width=round(60 / step), height=round(40 / step), step_deg=step)
        out.append(Scanner(eye=eye, target=np.zeros(3), az0_deg=look - 30, el0_deg=-20, **kw))
    return out


def _wall(x, y0, y1, z0, z1, leaf_id, b):
    g = np.stack(np.meshgrid(np.linspace(y0, y1, 11), np.linspace(z0, z1, 11), indexing="ij"), -1).reshape(-1, 2)
    b.add(np.c_[np.full(len(g), x), g], grid_triangles(10, 10), cls=PointClass.LEAF, leaf_id=leaf_id, plant_id=0)


def test_tls_density_falls_with_range_and_leaves_cast_shadows():
    # two vertical plates facing a station at x = -1.5: one at range 1.5 m, one at 3 m beside it (not hidden)
    b = SurfaceBuilder()
    _wall(0.0, -0.3, -0.1, 0.4, 0.6, 0, b)
    _wall(1.5, 0.1, 0.5, 0.3, 0.7, 1, b)
    scene = RayScene(b.build())
    h = _tls(scene, _station())
    lid = scene.surfaces.leaf_id[h["tri"]]
    dens = [np.sum(lid == 0) / (0.2 * 0.2), np.sum(lid == 1) / (0.4 * 0.4)]
    assert dens[0] / dens[1] == pytest.approx(((1.5 + 1.5) / 1.5) ** 2, rel=0.2)  # 1 / range^2
    # a plate right behind another gets (almost) nothing from this station; from a second station it does
    b = SurfaceBuilder()
    _wall(0.0, -0.1, 0.1, 0.35, 0.65, 0, b)
    _wall(0.3, -0.1, 0.1, 0.4, 0.6, 1, b)
    scene = RayScene(b.build())
    one = _tls(scene, _station())
    two = _tls(scene, _station((180.0, 140.0)))
    hidden = [np.sum(scene.surfaces.leaf_id[x["tri"]] == 1) for x in (one, two)]
    front = np.sum(scene.surfaces.leaf_id[one["tri"]] == 0)
    assert hidden[0] < 0.01 * front and hidden[1] > 0.2 * front


def test_tls_range_noise_and_mixed_pixels():
    b = SurfaceBuilder()
    _wall(0.0, -0.15, 0.15, 0.35, 0.65, 0, b)
    _wall(0.3, -0.4, 0.4, 0.1, 0.9, 1, b)
    scene = RayScene(b.build())
    st = _station()
    h = _tls(scene, st, sigma=0.003)
    front = (scene.surfaces.leaf_id[h["tri"]] == 0) & ~h["edge"]
    r = np.linalg.norm(h["points"][front] - st[0].eye, axis=1) - np.linalg.norm(h["surface"][front] - st[0].eye, axis=1)
    assert r.std() == pytest.approx(0.003, rel=0.1) and abs(r.mean()) < 3e-4
    # beams straddling the front plate's edge: mixed ranges between the plates, only when edge_mix > 0
    between = [
        ((x["points"][:, 0] > 0.02) & (x["points"][:, 0] < 0.28)).sum()
        for x in (_tls(scene, st), _tls(scene, st, edge_mix=1.0))
    ]
    assert between[0] == 0 and between[1] > 50


def test_tls_scene_stations_and_truth():
    sc = make_scene(layout="exp2", seed=3, density=0.3, scan=SCAN_MODELS["tls"], projected_cell_m=0.01)
    rec = sc.truth["scan"]
    n = rec["drawn"]["stations"]
    assert len(sc.cameras) == len(rec["cameras"]) == n and 1 <= n <= 3
    target = np.asarray(sc.truth["cameras"]["target_m"])
    for c in rec["cameras"]:
        eye = np.asarray(c["eye_m"])
        assert 1.5 - 1e-9 <= np.hypot(*(eye - target)[:2]) <= 3.0 + 1e-9 and 1.0 <= eye[2] <= 2.0
        assert -0.002 <= c["range_bias_m"] <= 0.002
    assert all(lf["hole_fraction"] == 0.0 for lf in sc.truth["leaves"])  # no textureless holes for a laser
    assert np.bincount(sc.camera_index[sc.camera_index >= 0], minlength=n).min() > 0
    assert (
        rec["points_per_plant"] == np.bincount(sc.labels["plant_id"][sc.labels["plant_id"] >= 0], minlength=2).tolist()
    )
