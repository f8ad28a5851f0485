"""PLY reading and writing: every encoding and type, faces, round trips, corrupt files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import laiflow.io as lio
from laiflow.cloud import Cloud
from laiflow.errors import InputError
from laiflow.io.ply import PLY_TYPES, read_ply
from laiflow.testing.files import make_ply


def _points(rng: np.random.Generator, n: int, offset: float = 0.0) -> np.ndarray:
    return rng.normal(scale=5.0, size=(n, 3)) + offset


ENCODINGS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("ftype", ["f8", "f4", "i4", "i2"])
@pytest.mark.parametrize("seed", [0, 7])
def test_ply_variants_round_trip(tmp_path: Path, encoding: str, ftype: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 60))
    xyz = _points(rng, n, offset=float(rng.uniform(-50, 50)))
    if ftype[0] == "i":
        xyz = np.round(xyz)
    xyz = xyz.astype(ftype)
    rgb = rng.integers(0, 256, size=(n, 3)).astype(np.uint8)
    conf = rng.random(n).astype(np.float32)
    ids = rng.integers(-1000, 1000, n).astype(np.int32)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "confidence": conf,
            "red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2], "segment": ids}  # fmt: skip
    faces = [
        [int(a) for a in rng.integers(0, n, size=int(rng.integers(3, 6)))] for _ in range(int(rng.integers(1, 30)))
    ]
    path = tmp_path / "scene.PLY"
    path.write_bytes(make_ply(cols, encoding, faces=faces, before=int(rng.integers(0, 4)), face_element="range_grid"))
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.input_points, xyz.astype(np.float64))
    np.testing.assert_allclose(cloud.colors, rgb / 255.0, atol=1e-7)
    np.testing.assert_array_equal(cloud.fields["confidence"], conf)
    np.testing.assert_array_equal(cloud.fields["segment"], ids)
    assert cloud.fields["segment"].dtype == np.int32
    assert cloud.meta["format"] == "ply"
    assert cloud.meta["ply_encoding"] == encoding
    assert cloud.meta["coord_dtype"] == np.dtype(ftype).name  # float32 files are quantised
    assert f"PLY has {len(faces)} range_grid elements: using its {n} vertices only" in cloud.meta["notes"]


def test_ply_float_colours_and_normals(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    n = 40
    xyz, rgb = _points(rng, n), rng.random((n, 3)).astype(np.float32)
    nrm = rng.normal(size=(n, 3))
    nrm = (nrm / np.linalg.norm(nrm, axis=1, keepdims=True)).astype(np.float32)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "nx": nrm[:, 0], "ny": nrm[:, 1], "nz": nrm[:, 2],
            "red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]}  # fmt: skip
    path = tmp_path / "a.ply"
    path.write_bytes(make_ply(cols, "binary_big_endian"))
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.colors, rgb)
    np.testing.assert_array_equal(cloud.normals, nrm)
    assert cloud.fields == {}


def test_ply_large_variable_lists_are_skipped_exactly(tmp_path: Path) -> None:
    """Mixed list lengths in long runs, then a trailing element that must still line up.

    (A ``face`` element would make the file a mesh: tests/test_io_mesh.py.)
    """
    rng = np.random.default_rng(11)
    n = 300
    xyz = _points(rng, n)
    sizes = np.repeat(rng.integers(3, 5, 60), rng.integers(1, 200, 60))
    faces = [list(range(s)) for s in sizes]
    columns = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}
    data = make_ply(columns, "binary_little_endian", faces=faces, face_element="range_grid")
    path = tmp_path / "grid.ply"
    path.write_bytes(data)
    cloud = read_ply(path)
    np.testing.assert_array_equal(cloud.points, xyz)
    assert cloud.meta["notes"] == [f"PLY has {len(faces)} range_grid elements: using its {n} vertices only"]
    path.write_bytes(data + b"\x00" * 5)  # faces end 5 bytes early: reported, not an error
    assert read_ply(path).meta["notes"][-1] == "ignored 5 bytes after the last PLY element"


@pytest.mark.parametrize("labels", [True, False])
def test_write_ply_labels_and_fields_utm(tmp_path: Path, labels: bool) -> None:
    rng = np.random.default_rng(5)
    n = 500
    raw = _points(rng, n, offset=0.0) + [512345.678, 4987654.321, 250.0]
    cloud = Cloud.from_input(
        raw, colors=rng.random((n, 3)), fields={"t": rng.random(n), "k": np.arange(n, dtype=np.int64)}
    )
    cloud.cls[:] = rng.integers(0, 5, n)
    cloud.leaf_id[:] = rng.integers(-1, 9, n)
    cloud.plant_id[:] = rng.integers(-1, 3, n)
    path = tmp_path / "seg.ply"
    (lio.write_segmented_ply if labels else lambda c, p: lio.write(c, p, labels=False))(cloud, path)
    back = lio.read(path)
    np.testing.assert_array_equal(back.input_points, raw)  # doubles: exact in the input frame
    np.testing.assert_array_equal(back.offset, cloud.offset)
    assert np.abs(back.colors - cloud.colors).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_array_equal(back.fields["t"], cloud.fields["t"])
    np.testing.assert_array_equal(back.fields["k"], np.arange(n))
    if labels:
        np.testing.assert_array_equal(back.fields["class"], cloud.cls)
        np.testing.assert_array_equal(back.fields["leaf_id"], cloud.leaf_id)
        np.testing.assert_array_equal(back.fields["plant_id"], cloud.plant_id)
        assert back.fields["class"].dtype == np.uint8
        header = path.read_bytes().split(b"end_header")[0]
        assert b"property uchar class" in header and b"property int leaf_id" in header
    else:
        assert "class" not in back.fields


def test_nan_rows_dropped_and_counted(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    xyz = _points(rng, 50)
    bad = [3, 17, 40]
    xyz[bad[0], 0], xyz[bad[1], 2], xyz[bad[2], 1] = np.nan, np.inf, -np.inf
    path = tmp_path / "nan.ply"
    for encoding in ("ascii", "binary_little_endian"):
        path.write_bytes(
            make_ply({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "i": np.arange(50, dtype=np.int32)}, encoding)
        )
        cloud = lio.read(path)
        assert len(cloud) == 47
        assert cloud.meta["n_dropped_nonfinite"] == 3 and cloud.meta["n_input_rows"] == 50
        keep = np.setdiff1d(np.arange(50), bad)
        np.testing.assert_array_equal(cloud.row_index, keep)
        np.testing.assert_array_equal(cloud.fields["i"], keep)
        assert any("dropped 3 of 50" in note for note in cloud.meta["notes"])


def _valid_ply() -> bytes:
    xyz = np.arange(30, dtype=np.float32).reshape(10, 3)
    return make_ply({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}, "binary_little_endian", faces=[[0, 1, 2]])


_HEAD = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
CORRUPT_PLY = [
    ("truncated binary", _valid_ply()[:-60], "binary PLY declares 10 vertices but the file holds only 6 (truncated?)"),
    (
        "header only",
        _valid_ply().split(b"end_header")[0] + b"end_header\n",
        "declares 10 vertices but the file holds only 0",
    ),
    ("no end_header", b"ply\nformat ascii 1.0\nelement vertex 1\n", "no 'end_header'"),
    ("not ply", b"plx\n1 2 3\n", "not a PLY file"),
    ("unknown type", _HEAD.replace(b"float y", b"float128 y") + b"1 2 3\n4 5 6\n", "unknown property type 'float128'"),
    ("bad format", _HEAD.replace(b"ascii", b"binary_middle_endian"), "unknown format"),
    ("too few rows", _HEAD + b"1 2 3\n", "declares 2 vertices but the file holds only 1"),
    ("too many rows", _HEAD + b"1 2 3\n4 5 6\n7 8 9\n", "holds 1 more rows"),
    ("stray text", _HEAD + b"1 2 3\n4 five 6\n", "line 9: PLY vertex row is not numbers"),
    ("short row", _HEAD + b"1 2 3\n4 5\n7 8 9\n", "line 9: PLY vertex row has 2 values, expected 3"),
    ("non-utf8 header", _HEAD.replace(b"comment", b"").replace(b"float x", b"float \xff\xfe"), "header is not UTF-8"),
    ("no vertex", b"ply\nformat ascii 1.0\nelement face 0\nend_header\n", "no 'vertex' element"),
    ("zero vertices", _HEAD.replace(b"vertex 2", b"vertex 0"), "declares 0 vertices"),
    ("no xyz", _HEAD.replace(b"float x", b"float q") + b"1 2 3\n4 5 6\n", "no x, y, z columns"),
    ("too many binary", _valid_ply().replace(b"element face 1", b"element face 0")[:-14] + b"\x00" * 36,
     "declares 10 vertices but holds 36 bytes more"),
    ("int out of range", _HEAD.replace(b"float z", b"uchar z") + b"1 2 300\n4 5 6\n", "out-of-range"),
    ("property first", b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "property before any element"),
    ("all nan", _HEAD + b"nan 1 1\n1 inf 1\n", "none has finite x, y, z"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "data", "fragment"), CORRUPT_PLY, ids=[c[0] for c in CORRUPT_PLY])
def test_corrupt_ply_is_one_line_input_error(tmp_path: Path, case: str, data: bytes, fragment: str) -> None:
    path = tmp_path / "scene.ply"
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        lio.read(path)
    message = str(err.value)
    assert fragment in message
    assert message.startswith(f"{path}: ") and "\n" not in message


finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    n=st.integers(1, 40),
    seed=st.integers(0, 2**31),
    offset=st.sampled_from([0.0, 1e3, 6.5e5, -4.2e6, 1e8]),
    colours=st.booleans(),
    values=st.lists(finite, min_size=3, max_size=3),
)
def test_ply_round_trip_property(
    tmp_path: Path, n: int, seed: int, offset: float, colours: bool, values: list[float]
) -> None:
    rng = np.random.default_rng(seed)
    raw = rng.normal(scale=rng.uniform(1e-3, 1e3), size=(n, 3)) + offset
    raw[0] = values
    rgb = rng.random((n, 3)) if colours else None
    cloud = Cloud.from_input(raw, colors=rgb)
    path = tmp_path / "p.ply"
    lio.write(cloud, path)
    back = lio.read(path)
    # The file holds cloud.input_points exactly; recentring on read may cost one ulp.
    ulp = np.spacing(np.abs(cloud.input_points).max())
    np.testing.assert_allclose(back.input_points, cloud.input_points, rtol=0, atol=2 * ulp)
    if colours:
        np.testing.assert_array_equal(back.colors, np.round(cloud.colors * 255).astype(np.uint8) / np.float32(255))
    else:
        assert back.colors is None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    encoding=st.sampled_from(ENCODINGS),
    cut=st.integers(0, 2000),
    flips=st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 255)), max_size=4),
)
def test_ply_fuzz_only_input_error(tmp_path: Path, encoding: str, cut: int, flips: list[tuple[int, int]]) -> None:
    rng = np.random.default_rng(0)
    xyz = _points(rng, 12)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "red": np.arange(12, dtype=np.uint8)}
    data = bytearray(make_ply(cols, encoding, faces=[[0, 1, 2], [2, 3, 4, 5]], before=2))
    for pos, byte in flips:
        data[pos % len(data)] = byte
    path = tmp_path / "f.ply"
    path.write_bytes(bytes(data[: max(1, len(data) - cut)]))
    try:
        cloud = read_ply(path)  # the reader itself, without read()'s safety net
    except InputError as exc:
        assert "\n" not in str(exc)
    else:
        assert len(cloud) > 0 and np.isfinite(cloud.points).all()


def test_every_ply_type_name_is_readable(tmp_path: Path) -> None:
    for name, code in PLY_TYPES.items():
        head = (
            "ply\nformat binary_little_endian 1.0\nelement vertex 2\n"
            f"property {name} x\nproperty {name} y\nproperty {name} z\nend_header\n"
        )
        path = tmp_path / f"{name}.ply"
        path.write_bytes(head.encode() + np.array([[1, 2, 3], [4, 5, 6]], dtype="<" + code).tobytes())
        np.testing.assert_array_equal(lio.read(path).points, [[1, 2, 3], [4, 5, 6]])
