"""Meshes as input (OBJ, GLB/glTF, PLY with faces): surface sampling with known answers, bad meshes, end to end."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import laiflow.io as lio
from laiflow.cli import main
from laiflow.errors import InputError, UsageError
from laiflow.io.mesh import MeshSampling, fan_triangles, surface_topology
from laiflow.synth.leaf import LeafParams, grid_triangles, leaf_surface
from laiflow.testing.files import make_ply, plant_mesh

trimesh = pytest.importorskip("trimesh")

#: The flat rectangle: LX x LY in NX x NY cells, z = 0; its median edge is the y step (see _rule).
LX, LY, NX, NY = 2.0, 1.1, 20, 8


def _grid(nx: int, ny: int) -> np.ndarray:
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def rectangle() -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.linspace(0, LX, NX + 1), np.linspace(0, LY, NY + 1), indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]), _grid(NX, NY)


def _colour_of(p: np.ndarray) -> np.ndarray:
    """The rectangle's colour field, linear in x and y (barycentric interpolation is exact on it)."""
    return np.column_stack([p[:, 0] / LX, p[:, 1] / LY, np.full(len(p), 0.5)])


def _rule() -> int:
    """One point per (median edge)^2: per quad 2 x-edges (0.1), 2 y-edges (0.1375), 2 diagonals; median 0.1375."""
    return math.ceil(LX * LY / (LY / NY) ** 2)


def _write(mesh, path: Path) -> Path:
    mesh.export(path)
    return path


def _vertex_coloured(v: np.ndarray, f: np.ndarray):
    rgba = np.column_stack([np.round(_colour_of(v) * 255), np.full(len(v), 255)]).astype(np.uint8)
    return trimesh.Trimesh(v, f, vertex_colors=rgba, process=False)


@pytest.mark.parametrize("ext", ["obj", "glb", "ply"])
def test_rectangle_points_lie_on_it_follow_the_rule_and_carry_interpolated_colours(tmp_path, ext):
    v, f = rectangle()
    path = _write(_vertex_coloured(v, f), tmp_path / f"rect.{ext}")
    cloud = lio.read(path)
    m = cloud.meta["mesh"]
    assert cloud.meta["format"] == ext
    assert len(cloud) == _rule() == m["sampling"]["n_points"] == 117
    assert m["sampling"]["spacing"] == pytest.approx(LY / NY, rel=1e-6)
    assert m["sampling"]["spacing_source"] == "median_edge_length" and m["sampling"]["seed"] == 0
    assert m["surface_area"] == pytest.approx(LX * LY, rel=1e-6)
    assert (m["n_faces"], m["n_vertices"], m["n_components"], m["watertight"]) == (2 * NX * NY, len(v), 1, False)
    p = cloud.input_points
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-9)
    assert (p[:, 0] >= -1e-9).all() and (p[:, 0] <= LX + 1e-6).all()
    assert (p[:, 1] >= -1e-9).all() and (p[:, 1] <= LY + 1e-6).all()
    assert m["colours"] == "vertex"
    np.testing.assert_allclose(cloud.colors, _colour_of(p), atol=1.0 / 255 + 1e-6)
    np.testing.assert_allclose(np.abs(cloud.normals[:, 2]), 1.0, atol=1e-6)


@pytest.mark.parametrize("ext", ["obj", "glb", "ply"])
def test_same_seed_same_points_other_seed_other_points(tmp_path, ext):
    v, f = rectangle()
    path = _write(_vertex_coloured(v, f), tmp_path / f"rect.{ext}")
    a = lio.read(path, mesh=MeshSampling(seed=4))
    b = lio.read(path, mesh=MeshSampling(seed=4))
    c = lio.read(path, mesh=MeshSampling(seed=5))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert len(c) == len(a) and not np.allclose(c.points, a.points)
    assert a.meta["mesh"]["sampling"]["seed"] == 4


def test_points_and_spacing_options_and_the_cap(tmp_path):
    v, f = rectangle()
    path = _write(_vertex_coloured(v, f), tmp_path / "rect.obj")
    assert len(lio.read(path, mesh=MeshSampling(points=1234))) == 1234
    spaced = lio.read(path, mesh=MeshSampling(spacing=0.05))
    assert len(spaced) == math.ceil(LX * LY / 0.05**2) == 880
    assert spaced.meta["mesh"]["sampling"]["spacing_source"] == "mesh_spacing"
    capped = lio.read(path, mesh=MeshSampling(max_points=100))
    assert len(capped) == 100 and capped.meta["mesh"]["sampling"]["capped_from"] == 117
    assert any("asks for 117 points; sampled the cap of 100" in n for n in capped.meta["notes"])
    with pytest.raises(UsageError, match="either --mesh-points or --mesh-spacing"):
        MeshSampling(points=10, spacing=0.1)
    with pytest.raises(UsageError, match="--mesh-points must be a whole number >= 1"):
        MeshSampling(points=0)
    with pytest.raises(UsageError, match="--mesh-spacing must be a positive number"):
        MeshSampling(spacing=float("nan"))


def test_points_are_spread_by_area_not_by_triangle(tmp_path):
    """A finely meshed unit square beside a coarse 2 x 2 square: 1/5 of the points on the first."""
    fine_v, fine_f = rectangle()
    fine_v = fine_v * [1 / LX, 1 / LY, 1]
    coarse_v = np.array([[3.0, 0, 0], [5, 0, 0], [5, 2, 0], [3, 2, 0]])
    coarse_f = np.array([[0, 1, 2], [0, 2, 3]]) + len(fine_v)
    mesh = trimesh.Trimesh(np.vstack([fine_v, coarse_v]), np.vstack([fine_f, coarse_f]), process=False)
    path = _write(mesh, tmp_path / "two.ply")
    n = 20000
    cloud = lio.read(path, mesh=MeshSampling(points=n))
    share = float((cloud.points[:, 0] < 2).mean())
    assert abs(share - 0.2) < 4 * math.sqrt(0.2 * 0.8 / n)
    assert cloud.meta["mesh"]["n_components"] == 2


def test_curved_analytic_leaf_points_lie_on_the_surface(tmp_path):
    """A synth blade (V-folded, twisted, drooping): every point on the triangles it was drawn from."""
    o3d = pytest.importorskip("open3d")
    lp = LeafParams(length_m=0.6, max_width_m=0.06)
    grid = leaf_surface(lp, 60, 8)[0]
    v, f = grid.reshape(-1, 3), grid_triangles(60, 8)
    for ext in ("obj", "glb", "ply"):
        cloud = lio.read(_write(trimesh.Trimesh(v, f, process=False), tmp_path / f"leaf.{ext}"))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(v.astype(np.float32), f.astype(np.uint32))
        d = scene.compute_distance(cloud.input_points.astype(np.float32)).numpy()
        assert d.max() < 1e-5, ext  # float32 distance: on the surface
        area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
        assert cloud.meta["mesh"]["surface_area"] == pytest.approx(area, rel=1e-5)
        assert cloud.meta["mesh"]["colours"] == "none" and cloud.colors is None


def _textured_rectangle():
    from PIL import Image

    v, f = rectangle()
    ramp = np.zeros((64, 64, 3), np.uint8)
    ramp[..., 0] = (np.arange(64) * 4)[None, :]  # red grows with u (x)
    ramp[..., 1] = 200
    uv = np.column_stack([v[:, 0] / LX, v[:, 1] / LY])
    mesh = trimesh.Trimesh(v, f, process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(ramp))
    return mesh


@pytest.mark.parametrize("ext", ["obj", "glb"])
def test_texture_colours_are_looked_up_at_each_point(tmp_path, ext):
    path = _write(_textured_rectangle(), tmp_path / f"tex.{ext}")
    cloud = lio.read(path, mesh=MeshSampling(points=2000))
    assert cloud.meta["mesh"]["colours"] == "texture"
    expect = np.round(cloud.points[:, 0] / LX * 63) * 4 / 255  # nearest texel of the ramp
    np.testing.assert_allclose(cloud.colors[:, 0], expect, atol=4.5 / 255)
    np.testing.assert_allclose(cloud.colors[:, 1], 200 / 255, atol=1e-6)


def test_glb_scene_meshes_are_placed_by_their_transforms_and_sampled_together(tmp_path):
    v, f = rectangle()
    scene = trimesh.Scene()
    scene.add_geometry(_vertex_coloured(v, f), node_name="a")
    move = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]) * 1.0
    move[:3, :3] *= 2.0  # scaled by 2: four times the area
    move[:3, 3] = [10.0, 0, 0]
    scene.add_geometry(_vertex_coloured(v, f), node_name="b", transform=move)
    path = _write(scene, tmp_path / "scene.glb")
    cloud = lio.read(path, mesh=MeshSampling(points=10000))
    m = cloud.meta["mesh"]
    assert m["n_parts"] == 2 and m["n_components"] == 2
    assert m["surface_area"] == pytest.approx(5 * LX * LY, rel=1e-5)
    p = cloud.input_points
    second = p[:, 0] > 5
    assert abs(second.mean() - 0.8) < 0.02
    np.testing.assert_allclose(p[~second, 2], 0.0, atol=1e-6)  # the first in z = 0
    np.testing.assert_allclose(p[second, 1], 0.0, atol=1e-5)  # the second rotated into y = 0
    assert (p[second, 2] >= -1e-5).all() and (p[second, 2] <= 2 * LY + 1e-5).all()


def test_closed_thin_shell_is_reported_watertight_with_its_thickness(tmp_path):
    slab = trimesh.creation.box(extents=[0.6, 0.08, 0.002])  # a 2 mm thick leaf meshed over both faces
    cloud = lio.read(_write(slab, tmp_path / "slab.obj"))
    m = cloud.meta["mesh"]
    assert m["watertight"] and m["n_components"] == 1 and m["n_closed_components"] == 1
    assert m["closed_area_fraction"] == pytest.approx(1.0)
    assert m["closed_thickness"] == pytest.approx(2 * 0.6 * 0.08 * 0.002 / slab.area, rel=1e-6)
    assert any("closed (watertight)" in n and "up to twice" in n for n in cloud.meta["notes"])
    flat = surface_topology(*rectangle())
    assert not flat["watertight"] and flat["n_closed_components"] == 0 and flat["closed_thickness"] is None


def test_topology_merges_vertices_split_at_seams():
    v, f = rectangle()
    split_v = v[f].reshape(-1, 3)  # every triangle with its own three vertices
    split_f = np.arange(len(split_v)).reshape(-1, 3)
    assert surface_topology(split_v, split_f)["n_components"] == 1


def test_ply_polygons_are_fanned_and_ascii_meshes_read(tmp_path):
    sq = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]])
    cols = {"x": sq[:, 0], "y": sq[:, 1], "z": sq[:, 2]}
    faces = [[0, 1, 2, 3], [1, 4, 5, 2]]
    for encoding in ("ascii", "binary_little_endian", "binary_big_endian"):
        path = tmp_path / f"quads-{encoding}.ply"
        path.write_bytes(make_ply(cols, encoding, faces=faces))
        cloud = lio.read(path, mesh=MeshSampling(points=500))
        m = cloud.meta["mesh"]
        assert (m["n_faces"], m["n_polygons_split"], m["surface_area"]) == (4, 2, pytest.approx(2.0)), encoding
        assert any("2 faces of 4 or more corners were split" in n for n in cloud.meta["notes"])
        assert any("face properties flag are not read" in n for n in cloud.meta["notes"])
        assert (cloud.points[:, 0] <= 2).all() and (cloud.points[:, 1] <= 1).all()
    np.testing.assert_array_equal(fan_triangles(np.array([[0, 1, 2, 3, 4]])), [[0, 1, 2], [0, 2, 3], [0, 3, 4]])


def test_a_mesh_file_without_faces_is_read_as_its_points(tmp_path):
    obj = tmp_path / "pts.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\n")
    cloud = lio.read(obj)
    assert len(cloud) == 4 and cloud.meta.get("mesh") is None
    assert cloud.meta["notes"] == ["OBJ has no faces: read its 4 vertices as a point cloud"]
    ply = tmp_path / "empty_faces.ply"
    ply.write_bytes(make_ply({"x": np.arange(3.0), "y": np.zeros(3), "z": np.zeros(3)}, "ascii", faces=[]))
    assert lio.read(ply).meta.get("mesh") is None and lio.read(ply).meta["notes"] == []


def test_mesh_options_on_a_point_cloud_are_ignored_with_a_note(tmp_path):
    ply = tmp_path / "cloud.ply"
    ply.write_bytes(make_ply({"x": np.arange(3.0), "y": np.zeros(3), "z": np.zeros(3)}, "binary_little_endian"))
    cloud = lio.read(ply, mesh=MeshSampling(points=10))
    assert len(cloud) == 3 and "--mesh-points / --mesh-spacing ignored" in cloud.meta["notes"][-1]


_TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
_PLY_HEAD = (
    "ply\nformat {enc} 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n"
    "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
)


def _bin_ply(xyz: list[list[float]], faces: list[list[int]], cut: int = 0) -> bytes:
    body = np.asarray(xyz, "<f8").tobytes()
    body += b"".join(bytes([len(t)]) + np.asarray(t, "<i4").tobytes() for t in faces)
    return _PLY_HEAD.format(enc="binary_little_endian", nf=len(faces)).encode() + body[: len(body) - cut]


def _gltf_without_buffer(tmp_path: Path) -> bytes:
    files = trimesh.Scene([trimesh.creation.box()]).export(file_type="gltf")
    return files["model.gltf"]


#: file name, contents (bytes, or a callable of tmp_path), fragment of the one-line error
BAD_MESHES = [
    ("two_corners.obj", _TRI + "f 1 2 3\nf 1 2\n", "line 5: a face with 2 corner(s)"),
    ("index_out_of_range.obj", _TRI + "f 1 2 9\n", "refers to a vertex that does not exist"),
    ("nan_vertex.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "vertices used by 1 faces have NaN or Inf"),
    ("zero_area.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "faces have zero total area"),
    ("nothing.obj", "# exported nothing\n", "holds no triangles and no points"),
    ("two_corners.ply", _bin_ply([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1]]), "PLY face 0 has 2 corner(s)"),
    ("index_out_of_range.ply", _bin_ply([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 7]]), "refers to vertex 7"),
    ("nan_vertex.ply", _bin_ply([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), "NaN or Inf coordinates"),
    ("zero_area.ply", _bin_ply([[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[0, 1, 2]]), "faces have zero total area"),
    ("truncated_faces.ply", _bin_ply([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]] * 4, cut=6), "is truncated"),
    (
        "ascii_bad_face.ply",
        (_PLY_HEAD.format(enc="ascii", nf=1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 x\n").encode(),
        "PLY face row is not a valid face",
    ),
    ("garbage.glb", b"glTF\x02\x00\x00\x00" + bytes(40), "cannot be read as GLB"),
    ("not_json.gltf", b"{not json", "not valid JSON"),
    ("missing_buffer.gltf", _gltf_without_buffer, "refers to gltf_buffer_0.bin, which is missing"),
]


def _main(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("name, content, fragment", BAD_MESHES, ids=[c[0] for c in BAD_MESHES])
def test_bad_mesh_is_one_line_input_error_and_exit_2(tmp_path, name, content, fragment):
    path = tmp_path / name
    data = content(tmp_path) if callable(content) else content
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    with pytest.raises(InputError) as err:
        lio.read(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and "\n" not in text and fragment in text, text
    rc, out, stderr = _main(["run", str(path), "--out", str(tmp_path / "out")])
    assert rc == 2 and out == "" and stderr == f"laiflow: error: {text}\n"
    assert not (tmp_path / "out" / "result.json").exists()


@pytest.mark.slow
def test_run_on_a_synthetic_plant_mesh_end_to_end(tmp_path):
    """``laiflow run plant.obj --plant-height H``: the sampled points are segmented.ply; area near the truth."""
    o3d = pytest.importorskip("open3d")
    mesh, truth = plant_mesh(seed=0)
    path = _write(mesh, tmp_path / "plant.obj")
    out = tmp_path / "out"
    height = truth["tallest_plant_height_m"]
    proc = subprocess.run(
        [sys.executable, "-m", "laiflow", "run", str(path), "--plant-height", str(height), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "result.json").read_text())
    m = res["input"]["mesh"]
    area = float(mesh.area)
    stored = trimesh.load(path, process=False)  # OBJ keeps 8 decimals: some tiny edges become zero
    edges = np.linalg.norm(stored.vertices[stored.faces] - stored.vertices[np.roll(stored.faces, -1, 1)], axis=2)
    edge = float(np.median(edges[edges > 0]))  # the blades' tips have zero-length edges: not counted
    assert res["input"]["format"] == "obj" and m["n_faces"] == len(mesh.faces)
    assert m["surface_area"] == pytest.approx(area, rel=1e-6)
    assert m["sampling"]["n_points"] == res["input"]["n_points"]
    assert m["sampling"]["n_points"] == pytest.approx(area / edge**2, abs=1.0)
    cloud = lio.read(out / "segmented.ply")
    assert len(cloud) == m["sampling"]["n_points"] and cloud.colors is not None
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32))
    d = scene.compute_distance(cloud.input_points[::50].astype(np.float32)).numpy()
    assert d.max() < 1e-5  # segmented.ply holds the sampled surface points
    err = res["leaf_area_m2"] / truth["total_leaf_area_m2"] - 1
    # measured -2.9 % (10 leaves found, 9 true) on this seed: reported in docs/robustness.md, not tuned
    assert abs(err) < 0.10, err


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="ground.ransac_plane finds no soil on noise-free soil sampled at 1.6 mm (8 mm rough): the soil band is "
    "clipped to 10 thresholds of the spacing (docs/robustness.md, meshes); seed 1 and 2 of three, seed 0 passes",
)
def test_dense_noise_free_soil_of_a_mesh_is_found(tmp_path):
    import laiflow

    mesh, truth = plant_mesh(seed=1)
    cloud = lio.read(_write(mesh, tmp_path / "plant.obj"))
    result = laiflow.run(cloud, plant_height=truth["tallest_plant_height_m"], progress=False)
    assert result["ground_plane"]["found"]
