"""Shape models and settings of the synthetic generator: today's scenes unchanged, each model's extremes as claimed."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest

from laiflow.cloud import PointClass
from laiflow.errors import UsageError
from laiflow.synth import make_scene
from laiflow.synth.leaf import LeafParams, leaf_surface, leaf_truth, twist_fraction, unrolled, width_profile
from laiflow.synth.models import SHAPE_MODELS, ShapeModel
from laiflow.synth.plant import REST_GAP_M, arch_leaf, make_plant
from laiflow.synth.surfaces import grid_size, leaf_truth_of

TINY = dict(density=0.03, projected_cell_m=0.006)
NEW_KEYS = ("setting", "height_definition", "shape_model", "plot")

# sha256 (first 20 hex digits) of scenes made at the branch point this generator grew from (70969e8):
# points and colours rounded to 1e-6, labels, and the truth (floats to 9 digits) without the new keys.
GOLDEN = {
    "exp2-s11": (dict(layout="exp2", seed=11, density=0.05, projected_cell_m=0.005), "834e81ca798c0bb2749a"),
    "exp1-s4-clean": (
        dict(
            layout="exp1",
            seed=4,
            density=0.05,
            noise=0.0,
            mismatch=0.0,
            floaters=0.0,
            transform=False,
            projected_cell_m=0.005,
        ),
        "bcbb57c5bfce83badd81",
    ),
    "grid-s7": (
        dict(layout="grid", rows=1, plants_per_row=3, seed=7, stage=[5, 8, 10], density=0.03, projected_cell_m=0.005),
        "c7bfc76e04d95cb44d8e",
    ),
}


def _rounded(x):
    if isinstance(x, float):
        return float(f"{x:.9g}")
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v) for v in x]
    return x


def _legacy_truth(truth: dict) -> dict:
    t = {k: v for k, v in truth.items() if k not in NEW_KEYS}
    t["params"] = {k: v for k, v in t["params"].items() if k not in ("shape", "setting")}
    return t


def _digest(sc) -> str:
    h = hashlib.sha256()
    for a in (sc.cloud.input_points, sc.cloud.colors):
        h.update((np.round(np.asarray(a, dtype=np.float64), 6) + 0.0).tobytes())
    for k in ("cls", "leaf_id", "plant_id"):
        h.update(np.ascontiguousarray(sc.labels[k]).tobytes())
    h.update(json.dumps(_rounded(_legacy_truth(sc.truth)), sort_keys=True).encode())
    return h.hexdigest()[:20]


@pytest.mark.parametrize("name", list(GOLDEN))
def test_default_scene_is_the_branch_points_bit_for_bit(name):
    kw, want = GOLDEN[name]
    sc = make_scene(**kw)
    assert _digest(sc) == want
    assert sc.truth["setting"] == "soil" and sc.truth["shape_model"] is None
    assert "kind" not in sc.truth["leaves"][0]  # model keys only in model scenes


def test_today_model_is_the_default_generator():
    kw = dict(layout="exp2", seed=3, **TINY)
    a, b = make_scene(**kw), make_scene(**kw, shape=SHAPE_MODELS["today"])
    assert np.array_equal(a.cloud.input_points, b.cloud.input_points)
    assert np.array_equal(a.cloud.colors, b.cloud.colors)
    assert all(np.array_equal(a.labels[k], b.labels[k]) for k in a.labels)
    tb = _legacy_truth(b.truth)
    for lf in tb["leaves"]:
        for k in ("kind", "whorl", "resting_on", "tip_drop_m"):
            lf.pop(k)
    for p in tb["plants"]:
        p.pop("stem_diameter_m"), p.pop("n_whorl_leaves")
    assert json.dumps(_legacy_truth(a.truth)) == json.dumps(tb)
    assert b.truth["shape_model"] == "today" and b.truth["params"]["shape"]["name"] == "today"


def test_one_axis_changes_only_that_axis():
    base = make_plant(np.zeros(3), stage=8, rng=5, model=SHAPE_MODELS["today"], shape_rng=9)
    ruff = make_plant(
        np.zeros(3), stage=8, rng=5, model=replace(SHAPE_MODELS["today"], ruffle_amp_m=(0.003, 0.003)), shape_rng=9
    )
    for a, b in zip(base.leaves, ruff.leaves):
        assert b.ruffle_amp_m == 0.003 and a.ruffle_amp_m == 0.0
        assert replace(b, ruffle_amp_m=0.0, ruffle_len_m=a.ruffle_len_m, ruffle_from=a.ruffle_from,
                       ruffle_phase=a.ruffle_phase, ruffle_len_ratio=a.ruffle_len_ratio) == a  # fmt: skip


def _flat(**kw) -> LeafParams:
    """A straight horizontal blade along +x, no fold, twist or waves."""
    return LeafParams(
        **{
            **dict(
                length_m=0.6,
                max_width_m=0.06,
                theta0_deg=90,
                theta_tip_deg=90,
                fold_deg=0,
                twist_deg=0,
                wave_amp_m=0,
            ),
            **kw,
        }
    )


def test_arching_tip_hangs_the_drawn_drop_below_the_arch():
    for drop in (0.10, 0.30):
        lp = arch_leaf(LeafParams(origin=(0, 0, 0.6), length_m=0.9, theta0_deg=35, theta_tip_deg=180), drop, base_z=0.0)
        mid = leaf_surface(lp, *grid_size(lp))[0][:, grid_size(lp)[1] // 2]
        assert mid[:, 2].max() - mid[-1, 2] == pytest.approx(drop, abs=0.002)
        tip = mid[-1] - mid[-4]
        assert tip[2] / np.linalg.norm(tip) < -0.99  # the tip hangs straight down (180 deg from the vertical)


def test_arching_scene_leaves_hang_10_to_30_cm():
    sc = make_scene(layout="exp1", seed=2, stage=10, shape=SHAPE_MODELS["arching"], **TINY)
    drops = np.array([lf["tip_drop_m"] for lf in sc.truth["leaves"]])
    assert drops.max() <= 0.30 + 1e-3
    assert np.sum((drops >= 0.10 - 1e-3) & (drops <= 0.30 + 1e-3)) >= 5  # the lowest ones lack room above the soil
    assert all(150 <= lp.theta_tip_deg <= 180 for lp in sc.plants[0].leaves[3:])


def _twist_angle(g: np.ndarray) -> np.ndarray:
    """Unwrapped angle (radians) of each row's margin-to-margin vector about the midrib, from the collar."""
    mid = g[:, g.shape[1] // 2]
    tan = np.gradient(mid, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    across = g[:, -1] - g[:, 0]
    across -= (across * tan).sum(1, keepdims=True) * tan
    ref = np.array([0.0, 1.0, 0.0])
    ref2 = np.cross(tan, ref)
    ang = np.arctan2((across * ref2).sum(1), (across * ref).sum(1))
    return np.unwrap(ang) - ang[0]


def test_full_twist_concentrated_mid_blade():
    lp = _flat(length_m=0.8, twist_deg=360, twist_centre=0.5, twist_width=0.1)
    g = leaf_surface(lp, *grid_size(lp))[0]
    ang = np.degrees(_twist_angle(g[:-2]))  # the tip row has no width
    u = 1.0 - (1.0 - np.linspace(0, 1, len(g))) ** 1.15
    assert abs(ang[-1]) == pytest.approx(360.0 * twist_fraction(lp, u[len(g) - 3 : len(g) - 2])[0], abs=1.0)
    assert abs(ang[-1]) > 355.0
    half = np.interp(180.0, np.abs(ang), u[: len(ang)])
    assert half == pytest.approx(0.5, abs=0.01)
    inner = (u[: len(ang)] > 0.3) & (u[: len(ang)] < 0.7)
    assert np.ptp(ang[inner]) > 0.9 * 360  # concentrated: >90 % of the turn within 0.3 < u < 0.7
    lin = leaf_surface(_flat(length_m=0.8, twist_deg=360, ridge_m=1e-6), 240, 48)[0]
    ang_l = np.degrees(_twist_angle(lin[:-2]))
    u_l = 1.0 - (1.0 - np.linspace(0, 1, 241)) ** 1.15
    assert np.abs(np.abs(ang_l) - 360 * u_l[:-2]).max() < 1.0  # linear when no centre is given


def _graph_area(lp: LeafParams, n_s: int = 6001, n_t: int = 801) -> float:
    """Area of a flat blade with ruffles as the graph z = f(s, lat) over its outline (independent quadrature)."""
    s = np.linspace(0.0, lp.length_m, n_s)
    u = s / lp.length_m
    hw = 0.5 * lp.max_width_m * width_profile(u, u_max=lp.u_max, base_frac=lp.base_width_frac)
    dhw = np.gradient(hw, s)
    rel = hw / hw.max()
    drel = np.gradient(rel, s)
    t = np.linspace(0.0, 1.0, n_t)
    x = np.clip((t - lp.ruffle_from) / (1 - lp.ruffle_from), 0, 1)
    grow, dgrow = x**2, np.where(x > 0, 2 * x / (1 - lp.ruffle_from), 0.0)
    total = 0.0
    for lam, ph in ((lp.ruffle_len_m, lp.ruffle_phase[0]), (lp.ruffle_len_m * lp.ruffle_len_ratio, lp.ruffle_phase[1])):
        k = 2 * np.pi / lam
        sn, cs = np.sin(k * s + ph)[:, None], np.cos(k * s + ph)[:, None]
        f_t = lp.ruffle_amp_m * rel[:, None] * dgrow[None] * sn  # d f / d t at fixed s
        f_s = lp.ruffle_amp_m * grow[None] * (drel[:, None] * sn + rel[:, None] * k * cs)  # d f / d s at fixed t
        f_lat = f_t / np.maximum(hw, 1e-12)[:, None]
        f_s_lat = f_s - f_t * t[None] * (dhw / np.maximum(hw, 1e-12))[:, None]  # d f / d s at fixed lat
        dens = np.sqrt(1 + f_lat**2 + f_s_lat**2) * hw[:, None]  # lat = t hw(s)
        total += np.trapezoid(np.trapezoid(dens, t, axis=1), s)
    return float(total)


def test_ruffles_add_the_area_of_the_ruffled_surface():
    lp = _flat(ruffle_amp_m=0.010, ruffle_len_m=0.03, ruffle_from=0.4, ruffle_phase=(0.3, 1.9), ruffle_len_ratio=1.07)
    ruffled = leaf_truth_of(lp)["area_m2"]
    smooth = leaf_truth_of(replace(lp, ruffle_amp_m=0.0))["area_m2"]
    expected = _graph_area(lp)
    assert ruffled == pytest.approx(expected, rel=1e-3)
    assert ruffled / smooth - 1 == pytest.approx(expected / smooth - 1, rel=0.02)
    assert ruffled / smooth - 1 > 0.10  # 10 mm ruffles at 3 cm add about a tenth to this blade
    g = leaf_surface(lp, *grid_size(lp))[0]
    assert np.abs(g[..., 2]).max() == pytest.approx(0.010, rel=0.02)  # amplitude at the widest margin


def test_asymmetric_halves_fold_curl_and_ridge():
    lp = _flat(width_asymmetry=0.2, fold_deg=10, fold_asymmetry_deg=16, ridge_m=-0.003, ridge_width_m=0.004)
    n_u, n_v = grid_size(lp)
    g = leaf_surface(lp, n_u, n_v)[0]
    row = g[int(0.6 * n_u) - 5 : int(0.6 * n_u) + 5].mean(0)  # at the widest point (u_max 0.6)
    mid = n_v // 2
    right = np.linalg.norm(np.diff(row[mid:], axis=0), axis=1).sum()
    left = np.linalg.norm(np.diff(row[: mid + 1], axis=0), axis=1).sum()
    assert right / left == pytest.approx(1.2 / 0.8, rel=0.02)
    assert row[mid, 2] == pytest.approx(-0.003, abs=1e-4)  # a groove along the midrib
    fold_r = np.degrees(np.arctan2(row[-1, 2] - row[-5, 2], row[-1, 1] - row[-5, 1]))
    fold_l = np.degrees(np.arctan2(row[0, 2] - row[4, 2], row[4, 1] - row[0, 1]))
    assert fold_r == pytest.approx(18.0, abs=0.5) and fold_l == pytest.approx(2.0, abs=0.5)
    curl = _flat(curl_deg=150, curl_width=0.15)
    n_u, n_v = grid_size(curl)
    c = leaf_surface(curl, n_u, n_v)[0][int(0.6 * n_u)]
    seg = np.diff(c[c.shape[0] // 2 :], axis=0)
    turn = np.degrees(np.arctan2(seg[-1, 2], seg[-1, 1]) - np.arctan2(seg[0, 2], seg[0, 1]))
    assert turn == pytest.approx(150.0, abs=6.0)  # the margin rolled up by the curl angle
    lat = leaf_surface(curl, n_u, n_v)[2][int(0.6 * n_u)]
    assert np.all(np.abs(lat[c[:, 2] > 1e-4]) > 0.8 * np.abs(lat).max())  # only the outer 15-20 % rises


def _section_sweep(g_row: np.ndarray) -> float:
    """Angle (degrees) a cross-section sweeps around its centroid."""
    p = g_row[:, 1:] - g_row[:, 1:].mean(0)
    return float(np.degrees(np.abs(np.unwrap(np.arctan2(p[:, 1], p[:, 0]))[-1] - np.arctan2(p[0, 1], p[0, 0]))))


def test_rolled_leaf_overlaps_without_touching_and_keeps_its_unrolled_area():
    lp = _flat(length_m=0.3, max_width_m=0.025, roll_deg=540, roll_spiral=0.25)
    assert lp.kind == "rolled"
    n_u, n_v = grid_size(lp)
    row = leaf_surface(lp, n_u, n_v)[0][int(0.55 * n_u)]
    assert _section_sweep(row) > 400  # the halves overlap: more than a full turn
    d = np.linalg.norm(row[:, None, 1:] - row[None, :, 1:], axis=2)
    far = np.abs(np.arange(len(row))[:, None] - np.arange(len(row))[None]) > 8
    assert d[far].min() > 5e-4  # the layers stay apart (a spiral)
    truth = leaf_truth_of(lp)
    assert truth == leaf_truth(leaf_surface(unrolled(lp), *grid_size(unrolled(lp)))[0])
    flat = leaf_truth(leaf_surface(_flat(length_m=0.3, max_width_m=0.025), 240, 32)[0])
    assert truth["area_m2"] == pytest.approx(flat["area_m2"], rel=1e-9)
    own = leaf_truth(leaf_surface(lp, n_u, n_v)[0])["area_m2"]
    assert own == pytest.approx(flat["area_m2"], rel=5e-3)  # rolling is isometric across the blade
    cup = _flat(length_m=0.3, max_width_m=0.025, roll_deg=200)
    row = leaf_surface(cup, *grid_size(cup))[0][int(0.55 * grid_size(cup)[0])]
    seg = np.diff(row[:, 1:], axis=0)
    turn = np.degrees(np.ptp(np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))))
    assert cup.kind == "cupped" and turn == pytest.approx(200.0 * (1 - 1 / len(seg)), abs=1.0)


@pytest.mark.parametrize("stage", [3, 12])
def test_v3_and_v12_plants_have_their_leaves(stage):
    sc = make_scene(layout="exp1", seed=stage, stage=stage, shape=SHAPE_MODELS["plants"], **TINY)
    p = sc.truth["plants"][0]
    assert p["stage"] == stage and 1 <= p["n_whorl_leaves"] <= 2
    assert p["n_leaves"] == stage + p["n_whorl_leaves"] == len(sc.plants[0].leaves)
    assert 4 <= p["n_leaves"] <= 14
    kinds = [lf["kind"] for lf in sc.truth["leaves"]]
    assert kinds[-1] == "rolled" and set(kinds[:stage]) == {"blade"}
    assert 0.005 <= p["stem_diameter_m"] <= 0.025


def test_plant_stages_stems_and_spacing_are_drawn_in_range():
    stages, diam = set(), []
    fast = dict(density=0.005, projected_cell_m=0.02, n_cameras=4)
    for seed in range(5):
        sc = make_scene(layout="row", n_plants=2, seed=seed, shape=SHAPE_MODELS["plants"], **fast)
        stages |= {p["stage"] for p in sc.truth["plants"]}
        diam += [p["stem_diameter_m"] for p in sc.truth["plants"]]
        assert 0.10 <= sc.truth["in_row_spacing_m"] <= 0.25
    assert min(stages) >= 3 and max(stages) <= 12 and len(stages) >= 3
    assert 0.005 <= min(diam) and max(diam) <= 0.025 and np.ptp(diam) > 0.008
    close = replace(SHAPE_MODELS["plants"], in_row_spacing_m=(0.10, 0.10))
    sc = make_scene(layout="row", n_plants=4, seed=1, shape=close, **fast)
    x = np.sort([p["base_m"][0] for p in sc.truth["plants"]])
    assert np.allclose(np.diff(x), 0.10, atol=0.061)  # +- 3 cm jitter each
    assert np.mean(np.diff(x)) == pytest.approx(0.10, abs=0.03)


def _mesh_distance(a: np.ndarray, b_verts: np.ndarray, b_grid: tuple[int, int]) -> float:
    from laiflow.synth.leaf import grid_triangles

    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(
        o3d.core.Tensor(b_verts.reshape(-1, 3).astype(np.float32)),
        o3d.core.Tensor(grid_triangles(*b_grid).astype(np.uint32)),
    )
    return float(rs.compute_distance(o3d.core.Tensor(a.reshape(-1, 3).astype(np.float32))).numpy().min())


def test_resting_leaves_touch_the_leaf_beneath_without_crossing_it():
    model = replace(SHAPE_MODELS["today"], name="rest", resting_share=1.0, tip_angle_deg=(150, 180))
    p = make_plant(np.zeros(3), stage=10, rng=4, model=model, shape_rng=4)
    free = make_plant(np.zeros(3), stage=10, rng=4, model=replace(model, resting_share=0.0), shape_rng=4)
    assert len(p.resting_on) >= 2
    for i, j in p.resting_on.items():
        up, low = p.leaves[i], p.leaves[j]
        assert j == i - 2 and up.theta_tip_deg > free.leaves[i].theta_tip_deg  # bent down
        gu, gl = leaf_surface(up, *grid_size(up))[0], leaf_surface(low, *grid_size(low))[0]
        d = min(_mesh_distance(gu, gl, grid_size(low)), _mesh_distance(gl, gu, grid_size(up)))
        assert 0.3 * REST_GAP_M < d < 2.0 * REST_GAP_M
        # not through it: bent 2 deg less, it is farther away; the scene's leaf keeps its own kind
        less = replace(up, theta0_deg=up.theta0_deg - 2, theta_tip_deg=up.theta_tip_deg - 2)
        assert _mesh_distance(leaf_surface(less, *grid_size(less))[0], gl, grid_size(low)) > d


def test_sheaths_wrap_the_stem_as_stem_class():
    sc = make_scene(layout="exp1", seed=5, stage=8, shape=SHAPE_MODELS["whorl"], **TINY)
    pl = sc.plants[0]
    assert len(pl.sheaths) == 8
    for (z0, z1, gap), lp in zip(pl.sheaths, pl.leaves):
        assert 0 <= z0 < z1 and z1 == pytest.approx(lp.origin[2] - pl.base[2]) and gap >= 0.001
    surf = sc.surfaces
    stem_v = surf.vertices[np.unique(surf.triangles[surf.cls == PointClass.STEM])]
    r = np.hypot(*(stem_v[:, :2] - pl.base[:2]).T)
    assert r.max() > pl.stem_radius_m + 0.0009  # the sleeves stand off the stem
    assert set(np.unique(sc.labels["leaf_id"][sc.labels["cls"] == PointClass.STEM])) == {-1}
    whorl = [lf for lf in sc.truth["leaves"] if lf["whorl"]]
    assert 1 <= len(whorl) <= 2 and whorl[-1]["kind"] == "rolled" and {w["kind"] for w in whorl[:-1]} <= {"cupped"}


@pytest.fixture(scope="module")
def potted():
    return make_scene(layout="exp2", seed=6, stage=7, setting="pot", transform=False, density=0.08, ground_keep=1.0,
                      projected_cell_m=0.006)  # fmt: skip


def test_pot_points_are_ground_and_heights_start_at_the_pot_soil(potted):
    t, sc = potted.truth, potted
    pot = t["pot"]
    assert t["setting"] == "pot" and "pot's soil" in t["height_definition"]
    m, cls = sc.metric_points(), sc.labels["cls"]
    hit_cls = np.zeros(len(m), bool)
    for p in t["plants"]:
        r = np.hypot(m[:, 0] - p["base_m"][0], m[:, 1] - p["base_m"][1])
        wall = (
            (r > pot["radius_m"] - 0.002)
            & (r < pot["radius_m"] + pot["lip_m"] + 0.004)
            & (m[:, 2] < pot["rim_m"] + 0.003)
        )
        hit_cls |= wall & (m[:, 2] > -pot["depth_m"] + 0.01)
        assert abs(p["base_m"][2]) < 0.02  # the foot on the pot's soil, at z ~ 0
        assert p["height_m"] == pytest.approx(
            sc.surfaces.vertices[np.unique(sc.surfaces.triangles[sc.surfaces.plant_id == p["id"]])][:, 2].max()
            - p["base_m"][2]
        )
    # Wall and rim points are ground (a few mismatches and floaters there are noise), the floor too.
    assert hit_cls.sum() > 50 and np.all(np.isin(cls[hit_cls], [PointClass.GROUND, PointClass.NOISE]))
    assert np.mean(cls[hit_cls] == PointClass.GROUND) > 0.95
    floor = np.abs(m[:, 2] + pot["depth_m"]) < 0.002
    assert floor.sum() > 20 and np.mean(cls[floor] == PointClass.GROUND) > 0.95
    d = np.hypot(*np.subtract(t["plants"][0]["base_m"][:2], t["plants"][1]["base_m"][:2]))
    assert d >= 2 * (pot["radius_m"] + pot["lip_m"])  # the pots do not overlap


def test_pot_keeps_the_plants_of_the_soil_scene(potted):
    soil = make_scene(layout="exp2", seed=6, stage=7, transform=False, density=0.02, projected_cell_m=0.01)
    for a, b in zip(soil.truth["leaves"], potted.truth["leaves"]):
        assert a["area_m2"] == pytest.approx(b["area_m2"], rel=1e-9)


def test_plant_only_cloud_has_no_ground():
    sc = make_scene(
        layout="exp1", seed=7, stage=8, setting="plant_only", transform=False, noise=0.0, mismatch=0.0, **TINY
    )
    assert not np.any(sc.labels["cls"] == PointClass.GROUND)
    assert not np.any(sc.surfaces.cls == PointClass.GROUND)
    p = sc.truth["plants"][0]
    stem = sc.metric_points()[sc.labels["cls"] == PointClass.STEM]
    assert p["base_m"][2] == 0.0 and stem[:, 2].min() >= -1e-6  # the stem starts at the cut
    assert "stem foot" in sc.truth["height_definition"] and sc.truth["setting"] == "plant_only"


EXTREMES = {
    "ruffles 3 cm, 10 mm": dict(ruffle_amp_m=0.010, ruffle_len_m=0.03, ruffle_from=0.4),
    "curl 150 deg over 10 %": dict(curl_deg=150, curl_width=0.10),
    "full twist, concentrated": dict(twist_deg=360, twist_centre=0.5, twist_width=0.08),
    "blunt, asymmetric, ridged": dict(tip_shape=1.0, width_asymmetry=0.2, fold_asymmetry_deg=20, ridge_m=0.003),
    "rolled whorl leaf": dict(length_m=0.3, max_width_m=0.025, fold_deg=0, wave_amp_m=0, roll_deg=560,
                              roll_spiral=0.25),
    "everything": dict(ruffle_amp_m=0.010, ruffle_len_m=0.03, curl_deg=150, twist_deg=360, twist_centre=0.5,
                       twist_width=0.08, tip_shape=1.0, width_asymmetry=0.2, ridge_m=0.003),
}  # fmt: skip


@pytest.mark.parametrize("name", list(EXTREMES))
def test_truth_of_extreme_blades_converges(name):
    lp = replace(LeafParams(length_m=0.9, max_width_m=0.09, theta0_deg=35, theta_tip_deg=170), **EXTREMES[name])
    truth = leaf_truth_of(lp)
    src = unrolled(lp)
    n_u, n_v = grid_size(src)
    fine = leaf_truth(leaf_surface(src, 4 * n_u, 4 * n_v)[0])
    assert truth["area_m2"] == pytest.approx(fine["area_m2"], rel=1e-3)
    assert truth["midrib_length_m"] == pytest.approx(fine["midrib_length_m"], rel=1e-4)
    assert truth["max_width_m"] == pytest.approx(fine["max_width_m"], rel=3e-3)


def test_bad_models_and_settings_are_usage_errors():
    with pytest.raises(UsageError, match="twist_deg"):
        ShapeModel(name="bad", twist_deg=(90.0, 10.0))
    with pytest.raises(UsageError, match="ruffle_amp_m"):
        ShapeModel(name="bad", ruffle_amp_m=(0.0, 0.5))
    with pytest.raises(UsageError, match="setting"):
        make_scene(setting="greenhouse")
    with pytest.raises(UsageError, match="ShapeModel"):
        make_scene(shape="arching")  # type: ignore[arg-type]


@pytest.mark.parametrize("name", [n for n in SHAPE_MODELS if n not in ("today",)])
def test_every_model_makes_a_scene_with_json_truth(name):
    sc = make_scene(layout="exp2", seed=1, shape=SHAPE_MODELS[name], **TINY)
    t = json.loads(json.dumps(sc.truth, allow_nan=False))
    assert t["shape_model"] == name and t["params"]["shape"]["name"] == name
    assert all(lf["area_m2"] > 0 for lf in t["leaves"]) and set(np.unique(sc.labels["cls"])) >= {0, 1, 2}
    assert t["total_leaf_area_m2"] == pytest.approx(sum(p["leaf_area_m2"] for p in t["plants"]))
