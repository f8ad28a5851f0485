"""Property-based invariants (hypothesis, few examples each to stay fast).

* every writer/reader pair round-trips the same cloud, labels included;
* the flow validator raises nothing but FlowError, whatever document it gets;
* areas do not depend on where the cloud is, how it is turned or (where stated) its unit;
* a permutation of the input rows changes no result beyond noise.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import laiflow
from laiflow import registry
from laiflow.cloud import Cloud
from laiflow.errors import FlowError
from laiflow.flow.spec import FLOW_KEYS, Flow, load_flow
from laiflow.geometry.area.lattice import lattice_area, lattice_triangles
from laiflow.geometry.area.projected import occupancy_area
from laiflow.geometry.area.som import leaf_surface_area
from laiflow.io import read, write
from laiflow.synth import make_scene
from laiflow.synth.primitives import maize_blade

FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])

seeds = st.integers(0, 2**31 - 1)


def rigid(seed: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A random rotation matrix and a translation of up to 1000 units (times ``scale``)."""
    gen = np.random.default_rng(seed)
    return Rotation.random(random_state=seed).as_matrix(), gen.uniform(-1000, 1000, 3) * scale


# ---------------------------------------------------------------- readers


@FAST
@given(seed=seeds, n=st.integers(1, 300), offset=st.sampled_from([0.0, 1e3, 5e6]), colours=st.booleans())
def test_every_format_round_trips_the_same_cloud(seed, n, offset, colours):
    gen = np.random.default_rng(seed)
    pts = gen.normal(size=(n, 3)) * gen.choice([1e-3, 1.0, 100.0]) + offset
    rgb = gen.integers(0, 256, (n, 3)).astype(np.float32) / 255 if colours else None
    cloud = Cloud.from_input(pts, colors=rgb, fields={"intensity": gen.random(n).astype(np.float32)})
    cloud.cls[:] = gen.integers(0, 5, n)
    cloud.leaf_id[:] = gen.integers(-1, 50, n)
    cloud.plant_id[:] = gen.integers(-1, 5, n)
    with tempfile.TemporaryDirectory() as d:
        for ext in ("ply", "pcd", "csv", "npz"):
            path = Path(d) / f"c.{ext}"
            write(cloud, path)
            back = read(path)
            np.testing.assert_array_equal(back.input_points, cloud.input_points, err_msg=ext)
            for name in ("class", "leaf_id", "plant_id"):
                want = getattr(cloud, "cls" if name == "class" else name)
                np.testing.assert_array_equal(np.asarray(back.fields[name]), want, err_msg=f"{ext} {name}")
            np.testing.assert_allclose(back.fields["intensity"], cloud.fields["intensity"], rtol=1e-6)
            if colours:
                np.testing.assert_allclose(back.colors, cloud.colors, atol=0.5 / 255)
            assert back.meta["n_dropped_nonfinite"] == 0


# ---------------------------------------------------------------- flow validator

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=12),
    st.sampled_from(["ground.ransac_plane", "area.som", "1", "", "nan"]),
)
anything = st.recursive(
    scalars,
    lambda c: st.one_of(
        st.lists(c, max_size=4),
        st.dictionaries(
            st.text(max_size=8) | scalars.filter(lambda x: x is not None and not isinstance(x, float)), c, max_size=4
        ),
    ),
    max_leaves=12,
)
stage_names = st.sampled_from(sorted(registry.available_names()) + ["area.nope", "nope", ""])


@st.composite
def flow_docs(draw):
    """Documents shaped like flows, with random mistakes in every place."""
    doc = {}
    for key in draw(st.lists(st.sampled_from([*FLOW_KEYS, "stagse", "extra"]), max_size=6, unique=True)):
        doc[key] = draw(anything)
    if draw(st.booleans()):
        doc["laiflow"] = draw(st.sampled_from([1, 2, "1", None]))
        doc["name"] = draw(st.sampled_from(["t", "", 3]))
        stages = []
        for _ in range(draw(st.integers(0, 5))):
            stage = {"type": draw(stage_names)}
            stage.update(
                draw(
                    st.dictionaries(
                        st.sampled_from(
                            [
                                "id",
                                "inputs",
                                "rows",
                                "iterations",
                                "threshold_spacing",
                                "cell_m",
                                "bogus",
                                "max_tilt_deg",
                            ]
                        ),
                        scalars,
                        max_size=3,
                    )
                )
            )
            stages.append(stage if draw(st.integers(0, 9)) else draw(anything))
        doc["stages"] = stages
    return doc


@FAST
@given(doc=st.one_of(flow_docs(), anything), overrides=st.lists(st.text(max_size=20), max_size=2))
def test_flow_validator_raises_only_flow_error_on_documents(doc, overrides):
    try:
        flow = load_flow(doc, overrides=overrides) if isinstance(doc, dict) else None
    except FlowError as exc:
        assert str(exc).splitlines()[0]
        return
    if flow is not None:
        assert isinstance(flow, Flow)
    if not isinstance(doc, dict):  # not a mapping: through a YAML file
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "f.yaml"
            p.write_text(yaml.safe_dump(doc))
            with pytest.raises(FlowError):
                load_flow(p)


@FAST
@given(
    text=st.lists(
        st.sampled_from(list("laiflow:1 stages-type[]{}\n\t\"'&*!|>%@`#,?.") + ["ground.ransac_plane", "\n  - "]),
        max_size=60,
    ).map("".join)
)
def test_flow_validator_raises_only_flow_error_on_yaml_text(text):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f.yaml"
        p.write_text(text)
        try:
            load_flow(p)
        except FlowError:
            pass


# ---------------------------------------------------------------- geometry invariance


@FAST
@given(seed=seeds, rows=st.integers(2, 12), cols=st.integers(2, 8), scale=st.sampled_from([1e-3, 0.3048, 1.0, 250.0]))
def test_lattice_area_is_rigid_and_scale_invariant(seed, rows, cols, scale):
    gen = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 0.6, rows), np.linspace(-0.05, 0.05, cols), indexing="ij")
    w = np.stack([u, v, 0.05 * np.sin(7 * u) + gen.normal(0, 0.003, u.shape)], axis=-1)
    r, t = rigid(seed)
    moved = (w @ r.T + t) * scale
    assert lattice_area(moved) == pytest.approx(lattice_area(w) * scale**2, rel=1e-9)


def _leaf_triangles(seed: int) -> np.ndarray:
    gen = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 0.4, 30), np.linspace(-0.04, 0.04, 6), indexing="ij")
    w = np.stack([u, v * (1 - u / 0.5), 0.2 * u**2 + gen.normal(0, 0.002, u.shape)], axis=-1)
    return lattice_triangles(w)


@FAST
@given(seed=seeds, k=st.integers(-4, 4), shift=st.tuples(st.integers(-50, 50), st.integers(-50, 50)))
def test_occupancy_area_exact_under_power_of_two_scale_and_cell_shifts(seed, k, shift):
    """Scaling everything by 2**k (cell too) and moving it by whole cells counts the same cells."""
    tri = _leaf_triangles(seed)
    up = np.array([0.0, 0.0, 1.0])
    cell = 0.002
    ref = occupancy_area(tri, normal=up, cell_size=cell).area_m2
    s = 2.0**k
    moved = tri * s + np.array([shift[0] * cell * s, shift[1] * cell * s, 0.37])
    assert occupancy_area(moved, normal=up, cell_size=cell * s).area_m2 == pytest.approx(ref * s * s, rel=1e-9)


@FAST
@given(seed=seeds)
def test_occupancy_area_rotation_invariant_within_the_boundary_cells(seed):
    tri = _leaf_triangles(seed)
    up = np.array([0.0, 0.0, 1.0])
    cell = 0.001
    ref = occupancy_area(tri, normal=up, cell_size=cell).area_m2
    r, t = rigid(seed)
    got = occupancy_area(tri @ r.T + t, normal=r @ up, cell_size=cell).area_m2
    perimeter = 2 * (0.4 + 0.08)  # the projected outline of the leaf, generously
    assert abs(got - ref) <= perimeter * cell  # only cells cut by the outline may flip


@SLOW
@given(seed=st.integers(0, 1000))
def test_leaf_surface_area_rigid_invariant(seed):
    leaf = maize_blade(n_points=2500, rng=seed % 7)
    ref = leaf_surface_area(leaf.points, rng=0).area_m2
    r, t = rigid(seed)
    got = leaf_surface_area(leaf.points @ r.T + t, rng=0).area_m2
    assert got == pytest.approx(ref, rel=0.02)
    assert ref == pytest.approx(leaf.area_m2, rel=0.08)


# ---------------------------------------------------------------- permutation of rows


@pytest.fixture(scope="module")
def small_plant():
    s = make_scene(layout="row", n_plants=1, seed=8, density=0.1, transform=False)
    h = float(s.truth["tallest_plant_height_m"])
    return s.cloud.input_points, h, laiflow.run(s.cloud.input_points, plant_height=h, progress=False)


@settings(
    max_examples=2, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)
@given(seed=seeds)
def test_row_permutation_changes_nothing_beyond_noise(small_plant, seed):
    pts, h, ref = small_plant
    perm = np.random.default_rng(seed).permutation(len(pts))
    res = laiflow.run(pts[perm], plant_height=h, progress=False)
    assert res.data["n_plants"] == ref.data["n_plants"]
    assert res.data["n_leaves"] == ref.data["n_leaves"]
    assert res.leaf_area_m2 == pytest.approx(ref.leaf_area_m2, rel=0.04)
    assert res.data["scale_m_per_unit"] == pytest.approx(ref.data["scale_m_per_unit"], rel=1e-3)
    back = np.empty_like(res.cloud.cls)
    back[perm] = res.cloud.cls
    assert (back == ref.cloud.cls).mean() > 0.97  # the same points get the same classes
