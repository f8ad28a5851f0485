"""PCD reading (ascii, binary, binary_compressed) and writing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import laiflow.io as lio
from laiflow.cloud import Cloud
from laiflow.errors import InputError
from laiflow.io.pcd import lzf_decompress, read_pcd, write_pcd


def make_pcd(fields: dict[str, np.ndarray], data: str, *, points: int | None = None) -> bytes:
    """Hand-made PCD bytes; ``fields`` maps name -> (N,) or (N, k) typed array."""
    n = len(next(iter(fields.values())))
    kinds = {"f": "F", "i": "I", "u": "U"}
    head = [
        "# .PCD v0.7", "VERSION 0.7", "FIELDS " + " ".join(fields),
        "SIZE " + " ".join(str(v.dtype.itemsize) for v in fields.values()),
        "TYPE " + " ".join(kinds[v.dtype.kind] for v in fields.values()),
        "COUNT " + " ".join(str(v.shape[1] if v.ndim == 2 else 1) for v in fields.values()),
        f"WIDTH {n}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {n if points is None else points}", f"DATA {data}",
    ]  # fmt: skip
    out = ("\n".join(head) + "\n").encode()
    if data == "ascii":
        cols = [v.reshape(n, -1) for v in fields.values()]
        rows = [" ".join(repr(c[i, j].item()) for c in cols for j in range(c.shape[1])) for i in range(n)]
        return out + ("\n".join(rows) + "\n").encode()
    arr = np.empty(n, dtype=[(k, "<" + v.dtype.str[1:], v.shape[1:]) for k, v in fields.items()])
    for k, v in fields.items():
        arr[k] = v
    return out + arr.tobytes()


def _packed(rgb: np.ndarray) -> np.ndarray:
    rgb = rgb.astype(np.uint32)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


@pytest.mark.parametrize("data", ["ascii", "binary"])
@pytest.mark.parametrize("rgb_type", ["F", "U"])
@pytest.mark.parametrize("seed", [1, 2])
def test_pcd_variants(tmp_path: Path, data: str, rgb_type: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 80))
    xyz = rng.normal(scale=3.0, size=(n, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, size=(n, 3))
    packed = _packed(rgb)
    nrm = rng.normal(size=(n, 3)).astype(np.float32)
    hist = rng.random((n, 4)).astype(np.float32)
    fields = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
              "rgb": packed.view(np.float32) if rgb_type == "F" else packed,
              "normal_x": nrm[:, 0], "normal_y": nrm[:, 1], "normal_z": nrm[:, 2],
              "_": np.zeros(n, np.float32), "label": rng.integers(0, 9, n).astype(np.uint16), "h": hist}  # fmt: skip
    path = tmp_path / "c.Pcd"
    path.write_bytes(make_pcd(fields, data))
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points, xyz.astype(np.float64))
    np.testing.assert_allclose(cloud.colors, rgb / 255.0, atol=1e-7)
    np.testing.assert_array_equal(cloud.normals, nrm)
    np.testing.assert_array_equal(cloud.fields["label"], fields["label"])
    assert cloud.fields["label"].dtype == np.uint16
    for k in range(4):
        np.testing.assert_array_equal(cloud.fields[f"h_{k}"], hist[:, k])
    assert set(cloud.fields) == {"label", "h_0", "h_1", "h_2", "h_3"}
    assert cloud.meta["format"] == "pcd" and cloud.meta["pcd_data"] == data


def test_pcd_ascii_rgb_printed_as_integer(tmp_path: Path) -> None:
    head = (
        "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
    )
    path = tmp_path / "i.pcd"
    path.write_bytes(head.encode() + f"1 2 3 {0xFF8000}\n4 5 6 {0x0000FF}\n".encode())
    np.testing.assert_allclose(lio.read(path).colors, [[1, 128 / 255, 0], [0, 0, 1]], atol=1e-7)


def test_pcd_organised_nan_points_dropped(tmp_path: Path) -> None:
    xyz = np.arange(24, dtype=np.float32).reshape(8, 3)
    xyz[[1, 6]] = np.nan
    path = tmp_path / "org.pcd"
    path.write_bytes(
        make_pcd({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}, "binary").replace(
            b"WIDTH 8\nHEIGHT 1", b"WIDTH 4\nHEIGHT 2"
        )
    )
    cloud = lio.read(path)
    assert len(cloud) == 6 and cloud.meta["n_dropped_nonfinite"] == 2
    np.testing.assert_array_equal(cloud.row_index, [0, 2, 3, 4, 5, 7])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_binary_compressed_from_open3d(tmp_path: Path, seed: int) -> None:
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(100, 3000))
    # Repetitive values so LZF uses back references (including overlapping ones).
    xyz = np.round(rng.normal(size=(n, 3)), 1)
    rgb = np.round(rng.random((n, 3)) * 4) / 4
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pc.colors = o3d.utility.Vector3dVector(rgb)
    path = tmp_path / "comp.pcd"
    o3d.io.write_point_cloud(str(path), pc, compressed=True)
    assert b"DATA binary_compressed" in path.read_bytes()[:400]
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points, xyz.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(cloud.colors, rgb, atol=0.5 / 255 + 1e-6)


def test_lzf_known_streams() -> None:
    # literal "abc", then a back reference of length 7 at distance 3 (overlapping copy).
    stream = bytes([2]) + b"abc" + bytes([(5 << 5) | 0, 2])
    assert lzf_decompress(stream, 10) == b"abcabcabca"
    with pytest.raises(ValueError, match="holds"):
        lzf_decompress(stream, 11)
    with pytest.raises(ValueError):
        lzf_decompress(bytes([(1 << 5), 9]), 3)  # reference before the start


@pytest.mark.parametrize("data", ["binary", "ascii"])
def test_write_pcd_round_trip_with_labels(tmp_path: Path, data: str) -> None:
    rng = np.random.default_rng(4)
    n = 300
    raw = rng.normal(size=(n, 3)) * 20 + [3.2e5, 5.1e6, 80.0]
    cloud = Cloud.from_input(
        raw, colors=rng.random((n, 3)), normals=rng.normal(size=(n, 3)), fields={"w": rng.random(n)}
    )
    cloud.leaf_id[:] = rng.integers(-1, 12, n)
    path = tmp_path / "w.pcd"
    write_pcd(cloud, path, data=data)
    back = read_pcd(path)
    np.testing.assert_array_equal(back.input_points, raw)
    np.testing.assert_array_equal(back.normals, cloud.normals)
    np.testing.assert_array_equal(back.fields["w"], cloud.fields["w"])
    np.testing.assert_array_equal(back.fields["leaf_id"], cloud.leaf_id)
    assert np.abs(back.colors - cloud.colors).max() <= 0.5 / 255 + 1e-6


def _lzf_literals(raw: bytes) -> bytes:
    """Valid LZF made of literal runs only (a trivial compressor)."""
    return b"".join(bytes([len(raw[i : i + 32]) - 1]) + raw[i : i + 32] for i in range(0, len(raw), 32))


def _valid_pcd(data: str = "binary") -> bytes:
    xyz = np.arange(30, dtype=np.float32).reshape(10, 3)
    if data != "binary_compressed":
        return make_pcd({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}, data)
    head = make_pcd({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}, "binary").split(b"DATA")[0]
    soa = np.ascontiguousarray(xyz.T).tobytes()  # field by field
    comp = _lzf_literals(soa)
    return head + b"DATA binary_compressed\n" + np.array([len(comp), len(soa)], "<u4").tobytes() + comp


def _bad_lzf() -> bytes:
    good = _valid_pcd("binary_compressed")
    start = good.index(b"binary_compressed\n") + len(b"binary_compressed\n") + 8
    return good[:start] + b"\xe0\x05" + good[start + 2 :]  # a back reference before any output


def test_binary_compressed_literal_stream(tmp_path: Path) -> None:
    path = tmp_path / "c.pcd"
    path.write_bytes(_valid_pcd("binary_compressed"))
    np.testing.assert_array_equal(read_pcd(path).points, np.arange(30).reshape(10, 3))


CORRUPT_PCD = [
    ("truncated", _valid_pcd()[:-20], "binary PCD declares 10 points but the file holds only 8 (truncated?)"),
    ("header only", _valid_pcd().split(b"DATA")[0] + b"DATA binary\n", "holds only 0"),
    ("no DATA", b"VERSION 0.7\nFIELDS x y z\n", "no DATA line"),
    ("bad type", _valid_pcd().replace(b"TYPE F F F", b"TYPE F Q F"), "unsupported TYPE Q"),
    ("size mismatch", _valid_pcd().replace(b"SIZE 4 4 4", b"SIZE 4 4"), "3 FIELDS but 2 SIZE"),
    ("compressed truncated", _valid_pcd().split(b"DATA")[0] + b"DATA binary_compressed\n\x05", "truncated"),
    ("bad data kind", _valid_pcd().replace(b"DATA binary", b"DATA zip"), "is not ascii, binary or binary_compressed"),
    ("ascii stray", _valid_pcd("ascii").replace(b"\n3.0 4.0 5.0", b"\n3.0 oops 5.0"),
     "line 13: PCD point row is not numbers"),
    ("ascii short", _valid_pcd("ascii")[:-30], "expected 10 rows"),
    ("compressed truncated stream", _valid_pcd("binary_compressed")[:-3], "(121 of 124 compressed bytes)"),
    ("compressed corrupt", _bad_lzf(), "data is corrupt (back reference out of range); re-save it as binary or ascii"),
    ("zero points", _valid_pcd().replace(b"POINTS 10", b"POINTS 0"), "declares 0 points"),
    ("non-utf8", _valid_pcd().replace(b"# .PCD", b"# \xff\xfe"), "header is not UTF-8"),
    ("no xyz", _valid_pcd().replace(b"FIELDS x y z", b"FIELDS a b c"), "no x, y, z columns"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "data", "fragment"), CORRUPT_PCD, ids=[c[0] for c in CORRUPT_PCD])
def test_corrupt_pcd(tmp_path: Path, case: str, data: bytes, fragment: str) -> None:
    path = tmp_path / "scan.pcd"
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        lio.read(path)
    assert fragment in str(err.value)
    assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    n=st.integers(1, 40),
    seed=st.integers(0, 2**31),
    offset=st.sampled_from([0.0, 999.0, 7.1e5, -3.3e6]),
    colours=st.booleans(),
    data=st.sampled_from(["binary", "ascii"]),
)
def test_pcd_round_trip_property(tmp_path: Path, n: int, seed: int, offset: float, colours: bool, data: str) -> None:
    rng = np.random.default_rng(seed)
    raw = rng.normal(scale=rng.uniform(1e-3, 1e3), size=(n, 3)) + offset
    cloud = Cloud.from_input(raw, colors=rng.random((n, 3)) if colours else None)
    path = tmp_path / "p.pcd"
    write_pcd(cloud, path, data=data)
    back = read_pcd(path)
    ulp = np.spacing(np.abs(cloud.input_points).max())
    np.testing.assert_allclose(back.input_points, cloud.input_points, rtol=0, atol=2 * ulp)
    if colours:
        np.testing.assert_array_equal(back.colors, np.round(cloud.colors * 255).astype(np.uint8) / np.float32(255))
    else:
        assert back.colors is None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    data=st.sampled_from(["ascii", "binary", "binary_compressed"]),
    cut=st.integers(0, 600),
    flips=st.lists(st.tuples(st.integers(0, 600), st.integers(0, 255)), max_size=4),
)
def test_pcd_fuzz_only_input_error(tmp_path: Path, data: str, cut: int, flips: list[tuple[int, int]]) -> None:
    raw = bytearray(_valid_pcd(data))
    for pos, byte in flips:
        raw[pos % len(raw)] = byte
    path = tmp_path / "f.pcd"
    path.write_bytes(bytes(raw[: max(1, len(raw) - cut)]))
    try:
        cloud = read_pcd(path)  # the reader itself, without read()'s safety net
    except InputError as exc:
        assert "\n" not in str(exc)
    else:
        assert len(cloud) > 0 and np.isfinite(cloud.points).all()
