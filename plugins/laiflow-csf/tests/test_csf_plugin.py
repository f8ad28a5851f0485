"""ground.csf on bumpy soil with plant-like columns: better soil labels than any single plane."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
import yaml

from laiflow.cloud import Cloud, PointClass
from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData
from laiflow_csf.cloth import cloth_ground, fit_plane, rotation_to_z
from laiflow_csf.stages import Csf


def bumpy_scene(
    seed: int,
    *,
    amplitude: float,
    wavelength: float,
    spacing: float = 0.01,
    tilt_deg: float = 0.0,
    unit: float = 1.0,
    shadow_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sinusoidal soil over 2 x 2 m plus four vertical stems with leaves; returns points, is_soil, up.

    ``shadow_m``: radius of the soil left unseen around each stem (occluded by the leaves).
    """
    rng = np.random.default_rng(seed)
    n_soil = int(4.0 / spacing**2)
    xy = rng.uniform(-1, 1, (n_soil, 2))
    phase = rng.uniform(0, 2 * np.pi, 2)

    def height(q: np.ndarray) -> np.ndarray:
        return (
            amplitude
            * np.sin(2 * np.pi * q[:, 0] / wavelength + phase[0])
            * np.cos(2 * np.pi * q[:, 1] / wavelength + phase[1])
        )

    soil = np.column_stack([xy, height(xy)])
    centres = rng.uniform(-0.7, 0.7, (4, 2))
    if shadow_m > 0:
        seen = np.min(np.linalg.norm(xy[:, None] - centres[None], axis=2), axis=1) > shadow_m
        soil = soil[seen]
    plants = []
    for c in centres:
        m = 1500
        h = rng.uniform(0.03, 0.9, m)
        a = rng.uniform(0, 2 * np.pi, m)
        stem = np.column_stack([c[0] + 0.012 * np.cos(a), c[1] + 0.012 * np.sin(a), 0.0 * h])
        stem[:, 2] = height(stem[:, :2]) + h
        # a drooping leaf: outward and down from a height on the stem
        t = rng.uniform(0, 1, m)
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        leaf = np.column_stack([c[0] + 0.4 * t * d[0], c[1] + 0.4 * t * d[1], 0.5 + 0.2 * t - 0.5 * t**2])
        leaf[:, :2] += rng.normal(0, 0.02, (m, 2)) * d[::-1] * [1, -1]
        plants += [stem, leaf]
    pts = np.concatenate([soil, *plants])
    is_soil = np.r_[np.ones(len(soil), bool), np.zeros(len(pts) - len(soil), bool)]
    up = np.array([0.0, 0.0, 1.0])
    if tilt_deg:
        rot = rotation_to_z(np.array([np.sin(np.radians(tilt_deg)), 0.0, np.cos(np.radians(tilt_deg))])).T
        pts, up = pts @ rot.T, rot @ up
    return pts / unit, is_soil, up


def f1(pred: np.ndarray, truth: np.ndarray) -> float:
    tp = np.sum(pred & truth)
    return 2 * tp / (pred.sum() + truth.sum())


def best_plane_labels(points: np.ndarray, is_soil: np.ndarray, up: np.ndarray, threshold: float) -> np.ndarray:
    """The best any single plane can do: least squares through the TRUE soil points."""
    normal, offset, _ = fit_plane(points[is_soil], up=up)
    return np.abs(points @ normal + offset) <= threshold


def run_stage(points: np.ndarray, up: np.ndarray | None = None, **params: object) -> tuple[FlowData, RunContext]:
    data = FlowData(cloud=Cloud(points))
    if up is not None:
        data.up = up
    ctx = RunContext(options=RunOptions(seed=1), stage_id="ground.csf")
    return Csf(Csf.Params(**params)).run(data, ctx), ctx


@pytest.mark.parametrize("seed, amplitude, wavelength", [(0, 0.06, 1.2), (1, 0.10, 1.6), (2, 0.04, 0.9)])
def test_csf_labels_bumpy_soil_better_than_any_plane(seed: int, amplitude: float, wavelength: float) -> None:
    pts, soil, up = bumpy_scene(seed, amplitude=amplitude, wavelength=wavelength, shadow_m=0.15)
    data, ctx = run_stage(pts, up=up)
    got = data.cloud.cls == PointClass.GROUND
    threshold = 3.0 * data.spacing
    plane = best_plane_labels(pts, soil, up, threshold)
    assert f1(got, soil) > 0.95
    assert f1(got, soil) > f1(plane, soil) + 0.15
    # plant points far above the soil are never soil
    assert not got[~soil & (pts[:, 2] > 0.3)].any()
    # data.ground: a plane through the soil, normal up, with the note that it is uneven
    assert data.ground is not None and data.ground.found
    assert data.ground.normal @ up > 0.99
    assert "uneven soil" in data.ground.reason
    assert any(w["code"] == "uneven_soil" for w in ctx.warnings)


def test_csf_flat_soil_is_quiet_and_exact() -> None:
    pts, soil, up = bumpy_scene(3, amplitude=0.0, wavelength=1.0)
    data, ctx = run_stage(pts, up=up)
    got = data.cloud.cls == PointClass.GROUND
    assert f1(got, soil) > 0.97
    assert not any(w["code"] == "uneven_soil" for w in ctx.warnings)
    assert abs(data.ground.offset) < 0.005 and data.ground.normal[2] > 0.9999


@pytest.mark.parametrize("tilt_deg, unit", [(25.0, 1.0), (10.0, 0.001)])
def test_csf_tilted_and_in_millimetres(tilt_deg: float, unit: float) -> None:
    """No --up: the up direction comes from a plane fit; thresholds follow the spacing, so units do not matter."""
    pts, soil, up = bumpy_scene(4, amplitude=0.05, wavelength=1.2, tilt_deg=tilt_deg, unit=unit)
    data, _ = run_stage(pts)
    got = data.cloud.cls == PointClass.GROUND
    assert f1(got, soil) > 0.95
    assert data.ground.normal @ up > 0.98


def test_cloth_ground_does_not_mutate_and_is_silent(capfd: pytest.CaptureFixture[str]) -> None:
    pts, _, up = bumpy_scene(5, amplitude=0.05, wavelength=1.0, spacing=0.02)
    before = pts.copy()
    res = cloth_ground(pts, up=up, cloth_resolution=0.1, class_threshold=0.03)
    assert np.array_equal(pts, before)
    assert res.is_ground.shape == (len(pts),)
    out, _ = capfd.readouterr()
    assert out == ""


def test_cloth_ground_gives_the_same_soil_every_call() -> None:
    """The CSF package's OpenMP loops race with 2 threads (4 ground sets in 20 calls on a potted plant): one thread."""
    from laiflow.synth import make_scene
    from laiflow.testing.shapes import in_a_pot

    s = make_scene(layout="row", n_plants=1, seed=3, density=0.1, transform=False)
    cloud, _ = in_a_pot(s.cloud.input_points, s.labels["cls"], rng=np.random.default_rng(0))
    up = np.array([0.0, 0.0, 1.0])
    runs = [cloth_ground(cloud, up=up, cloth_resolution=0.02, class_threshold=0.01) for _ in range(8)]
    assert all(np.array_equal(r.is_ground, runs[0].is_ground) and r.rms == runs[0].rms for r in runs[1:])


@pytest.mark.parametrize("up", [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.5, 0.8]])
def test_rotation_to_z(up: list[float]) -> None:
    u = np.asarray(up, float) / np.linalg.norm(up)
    r = rotation_to_z(u)
    np.testing.assert_allclose(r @ u, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_params_are_validated() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        Csf.Params(rigidness=4)
    with pytest.raises(ValidationError):
        Csf.Params(cloth_resolution=1.0)


def test_a_potted_plant_runs_again_with_the_soil_at_the_pot_s_rim() -> None:
    """laiflow.run's second pass over a potted plant gives ground.csf the pot's rim as RunOptions.soil_plane."""
    import laiflow
    from laiflow.synth import make_scene
    from laiflow.testing.shapes import in_a_pot

    s = make_scene(layout="row", n_plants=1, seed=3, density=0.1, transform=False)
    cloud, in_pot = in_a_pot(s.cloud.input_points, s.labels["cls"], rng=np.random.default_rng(0))
    flow = yaml.safe_load((resources.files("laiflow") / "flows" / "paper.yaml").read_text())
    flow["stages"][0] = {"type": "ground.csf"}
    h = float(s.truth["tallest_plant_height_m"])
    res = laiflow.run(cloud, flow, plant_height=h, up="z", progress=False)
    one = laiflow.run(cloud, flow, plant_height=h, up="z", progress=False, plants__stems__below_foot_spacing="null")
    codes = [w["code"] for w in res.warnings]
    assert "pot" in codes and "below_stem_foot" not in codes and "pot" not in [w["code"] for w in one.warnings]
    given = res.data["provenance"]["options"]["soil_plane"]
    g = res.flow_data.ground
    assert given is not None and np.allclose([*g.normal, g.offset], given, rtol=0, atol=1e-12) and g.found
    lid, cls = np.asarray(res.cloud.leaf_id), np.asarray(res.cloud.cls)
    assert not (in_pot & (lid >= 0)).any() and np.isin(cls[in_pot], [PointClass.GROUND, PointClass.NOISE]).all()
    assert (np.asarray(one.cloud.leaf_id)[in_pot] >= 0).mean() > 0.5  # one pass: the pot is a leaf
    # the scene is metric: measured from the rim, not the pot's bottom, the scale is nearer 1
    # (ground.csf's plane through a pot tilts, so the rim plane does too: not as near as RANSAC's)
    assert abs(res.flow_data.scale_m_per_unit - 1) < abs(one.flow_data.scale_m_per_unit - 1) - 0.03
