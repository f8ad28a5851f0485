"""laiflow.viz: backend selection, cameras, and image checks of every figure on a small scene."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import laiflow
import laiflow.viz as viz
from laiflow.cloud import PointClass
from laiflow.errors import LaiflowError
from laiflow.result import Result
from laiflow.viz import render
from laiflow.viz.palette import CLASS_COLORS, CONTEXT_COLOR, KIND_COLORS, instance_colors

SIZE = (400, 300)


@pytest.fixture(scope="module")
def run():
    from laiflow.synth import make_scene

    scene = make_scene(layout="exp2", seed=5, density=0.25)
    result = laiflow.run(scene.cloud, "laiflow", plant_height=scene.truth["tallest_plant_height_m"])
    return result, (scene.truth, scene.labels)


def _count(img: np.ndarray, rgb, tol: int = 3) -> int:
    target = np.round(np.asarray(rgb) * 255).astype(int)
    return int((np.abs(img.astype(int) - target).max(axis=2) <= tol).sum())


def test_backend_is_set_before_rendering():
    name = viz.backend()
    assert name in ("osmesa", "egl")
    assert os.environ[render.ENV] == dict(render.BACKENDS)[name]


@pytest.mark.parametrize(
    "works, expected",
    [({"vtkOSOpenGLRenderWindow", "vtkEGLRenderWindow"}, "osmesa"), ({"vtkEGLRenderWindow"}, "egl")],
)
def test_select_backend_prefers_osmesa_and_falls_back_to_egl(monkeypatch, works, expected):
    monkeypatch.delenv(render.ENV, raising=False)
    tried = []
    assert render.select_backend(lambda cls: tried.append(cls) or cls in works) == expected
    assert os.environ[render.ENV] == dict(render.BACKENDS)[expected]
    assert tried[0] == "vtkOSOpenGLRenderWindow"


def test_select_backend_fails_in_one_line_and_respects_the_user(monkeypatch):
    monkeypatch.delenv(render.ENV, raising=False)
    with pytest.raises(LaiflowError, match="libosmesa6") as exc:
        render.select_backend(lambda cls: False)
    assert "\n" not in str(exc.value)
    monkeypatch.setenv(render.ENV, "vtkEGLRenderWindow")
    assert render.select_backend(lambda cls: pytest.fail("a preset backend is not probed")) == "egl"


def test_probe_survives_a_broken_osmesa(tmp_path, monkeypatch):
    # A libOSMesa that cannot load makes VTK crash: the probe runs in a child process.
    for name in ("libOSMesa.so", "libOSMesa.so.8", "libOSMesa.so.6"):
        (tmp_path / name).write_bytes(b"not a library")
    assert render.probe_backend("vtkOSOpenGLRenderWindow")
    assert not render.probe_backend("vtkNoSuchRenderWindow")
    monkeypatch.setenv("LD_LIBRARY_PATH", str(tmp_path))
    assert not render.probe_backend("vtkOSOpenGLRenderWindow")


unit = st.tuples(*[st.floats(-1, 1)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.2)


@settings(max_examples=40, deadline=None)
@given(up=unit, seed=st.integers(0, 2**31 - 1))
def test_camera_presets_are_relative_to_up(up, seed):
    rng = np.random.default_rng(seed)
    up = up / np.linalg.norm(up)
    pts = rng.normal(size=(300, 3)) * rng.uniform(0.1, 3, 3)
    for name, preset in render.PRESETS.items():
        focal, d, view_up, bounds = render.camera_for(pts, up, preset=name)
        assert np.isclose(np.linalg.norm(d), 1) and np.isclose(np.linalg.norm(view_up), 1)
        assert np.degrees(np.arcsin(np.clip(d @ up, -1, 1))) == pytest.approx(preset.elevation_deg, abs=1e-3)
        assert abs(d @ view_up) < 1e-9
        assert np.all(np.asarray(bounds[::2]) <= focal + 1e-12) and np.all(focal <= np.asarray(bounds[1::2]) + 1e-12)
    # the same scene gives the same camera
    a, b = render.camera_for(pts, up), render.camera_for(pts.copy(), up)
    assert all(np.allclose(x, y) for x, y in zip(a, b))


def test_side_view_looks_across_the_long_axis():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(500, 3)) * [0.05, 2.0, 0.3]  # long along y, z up
    _, d, _, _ = render.camera_for(pts, np.array([0, 0, 1.0]), preset="side")
    assert abs(d[1]) < 0.05 and abs(d[2]) < 1e-9


def test_instance_colours_are_distinct_and_reproducible():
    ids = np.arange(60)
    c = instance_colors(ids)
    assert c.shape == (60, 3) and np.all((c >= 0) & (c <= 1))
    assert np.array_equal(c, instance_colors(ids))
    assert np.min(np.abs(np.diff(c, axis=0)).max(axis=1)) > 0.1  # neighbours never look alike
    assert np.array_equal(instance_colors([7]), c[7:8])


def test_cloud_by_class_shows_each_class(run, tmp_path):
    result, _ = run
    img = viz.cloud_by_class(result, size=SIZE, legend=False, title=None, save=tmp_path / "c.png")
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    for cls in (PointClass.GROUND, PointClass.LEAF, PointClass.STEM):
        assert (result.cloud.cls == cls).any()
        assert _count(img, CLASS_COLORS[cls]) > 20, cls
    assert (
        _count(img, CLASS_COLORS[PointClass.UNASSIGNED]) < 0.02 * img.shape[0] * img.shape[1]
        or (result.cloud.cls == PointClass.UNASSIGNED).mean() > 0.01
    )
    from PIL import Image

    assert np.array_equal(np.asarray(Image.open(tmp_path / "c.png").convert("RGB")), img)
    assert np.array_equal(viz.cloud_by_class(result, size=SIZE, legend=False, title=None), img)  # reproducible


def test_legend_is_drawn(run):
    result, _ = run
    bare = viz.cloud_by_class(result, size=SIZE, legend=False, title=None)
    with_legend = viz.cloud_by_class(result, size=SIZE, title=None)
    corner = (slice(0, 60), slice(SIZE[0] - 150, SIZE[0]))
    assert not np.array_equal(bare[corner], with_legend[corner])


def test_leaves_by_instance_shows_each_leaf_colour(run):
    result, _ = run
    img = viz.leaves_by_instance(result, size=SIZE, labels=False, show_context=False, title=None)
    ids, counts = np.unique(result.cloud.leaf_id[result.cloud.leaf_id >= 0], return_counts=True)
    assert len(ids) >= 4
    seen = [(_count(img, c) > 0) for c in instance_colors(ids[counts > 150])]
    assert np.mean(seen) >= 0.8
    assert _count(img, CLASS_COLORS[PointClass.GROUND]) == 0  # soil is not drawn
    labelled = viz.leaves_by_instance(result, size=SIZE, show_context=True, title=None)
    assert _count(labelled, CONTEXT_COLOR) > 0 and not np.array_equal(labelled, img)


def test_skeleton_figure_marks_endpoints_and_intersections(run):
    result, _ = run
    img = viz.skeleton_figure(result, size=SIZE, title=None, show_points=False, midribs=False)
    kinds = np.concatenate([cs.skeleton.kind for cs in result.flow_data.skeletons.values()])
    for k in (1, 2):
        assert (kinds == k).any()
        assert _count(img, KIND_COLORS[k], tol=60) > 0, k
    with_midribs = viz.skeleton_figure(result, size=SIZE, title=None, show_points=False)
    assert not np.array_equal(img, with_midribs)


def test_lattice_figure_draws_wireframes_over_points(run):
    result, _ = run
    img = viz.lattice_figure(result, size=SIZE, title=None)
    assert _count(img, (0, 0, 0), tol=40) > 100
    assert sum(_count(img, c) > 0 for c in instance_colors(list(result.flow_data.leaves))) >= 3


def test_occupancy_figure_fills_cells(run):
    result, _ = run
    img = viz.occupancy_figure(result, size=SIZE)
    assert _count(img, CLASS_COLORS[PointClass.LEAF], tol=2) > 500
    bare = Result(result.data, result.cloud, None)
    with pytest.raises(LaiflowError, match="occupancy grid"):
        viz.occupancy_figure(bare)
    with pytest.raises(LaiflowError, match=r"laiflow.run"):
        viz.leaves_by_instance(bare)


def test_plant_bar_chart_with_and_without_truth(run):
    result, truth = run
    from laiflow.viz.charts import TRUTH_COLOR

    alone = viz.plant_bar_chart(result, size=SIZE)
    both = viz.plant_bar_chart(result, truth=truth, size=SIZE)
    assert _count(alone, TRUTH_COLOR, tol=2) == 0 and _count(both, TRUTH_COLOR, tol=2) > 200
    assert _count(alone, CLASS_COLORS[PointClass.LEAF], tol=2) > 200
    pairs = viz.match_plants(result, truth)
    assert len(pairs) >= 1 and len(set(pairs.values())) == len(pairs)


def test_leaf_table_lists_every_leaf_with_flags(run):
    result, truth = run
    t = viz.leaf_table(result)
    assert t._repr_html_() == str(t)
    assert t.count("<tr") == len(result.leaves) + 1
    n_flagged = sum(1 for l in result.leaves if l["flags"])
    assert t.count("<tr class='flag'>") == n_flagged
    tt = viz.leaf_table(result, truth=truth)
    assert "true area" in tt and tt.count("<tr") == len(result.leaves) + 1
    s = viz.truth_table(result, truth)
    assert "LAI" in s and "recall" in s
    assert f"{result.leaf_area_m2:.4f}" in viz.summary_table(result)


def test_plot_top_view_colours_each_plant_and_marks_its_stem(run):
    result, _ = run
    img = viz.plot_top_view(result, size=SIZE)
    assert img.shape == (SIZE[1], SIZE[0], 3)
    ids = [p["id"] for p in result.plants]
    assert sum(_count(img, c, tol=8) > 20 for c in instance_colors(ids)) == len(ids)  # every plant's colour
    assert _count(img, (0, 0, 0), tol=30) > 30  # the stem markers
    with pytest.raises(LaiflowError, match=r"laiflow\.run"):
        viz.plot_top_view(Result(result.data, result.cloud, None))
