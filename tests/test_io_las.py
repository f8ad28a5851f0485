"""LAS / LAZ through laspy: scaled UTM coordinates, colours, fields, streaming."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
import pytest

import laiflow.io as lio
from laiflow.errors import InputError


def make_las(path: Path, rng: np.random.Generator, n: int, *, eight_bit: bool = False, rgb: bool = True) -> dict:
    """Write a LAS/LAZ file with UTM-sized coordinates at 1 mm scale; return what is in it."""
    origin = np.array([rng.uniform(2e5, 8e5), rng.uniform(1e6, 9e6), rng.uniform(0, 2000)])
    raw = origin + rng.uniform(0, 30, size=(n, 3))
    header = laspy.LasHeader(point_format=3 if rgb else 1, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(origin / 1000) * 1000
    header.add_extra_dims([laspy.ExtraBytesParams(name="confidence", type=np.float32),
                           laspy.ExtraBytesParams(name="tree", type=np.int32)])  # fmt: skip
    las = laspy.LasData(header)
    las.x, las.y, las.z = raw[:, 0], raw[:, 1], raw[:, 2]
    colours = rng.integers(0, 256 if eight_bit else 65536, size=(n, 3))
    if rgb:
        las.red, las.green, las.blue = colours[:, 0], colours[:, 1], colours[:, 2]
    las.intensity = rng.integers(0, 65536, n)
    las.classification = rng.integers(0, 20, n)
    las.confidence = rng.random(n).astype(np.float32)
    las.tree = rng.integers(-5, 5, n)
    las.write(str(path))
    # What the file really holds: coordinates quantised to the 1 mm grid.
    stored = np.round((raw - header.offsets) / 0.001) * 0.001 + header.offsets
    return {"raw": raw, "stored": stored, "colours": colours, "las": las}


@pytest.mark.parametrize("ext", ["las", "laz", "LAZ"])
@pytest.mark.parametrize("seed", [0, 1])
def test_las_utm_millimetre_precision(tmp_path: Path, ext: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    path = tmp_path / f"plot.{ext}"
    truth = make_las(path, rng, int(rng.integers(50, 3000)))
    cloud = lio.read(path)
    assert np.abs(cloud.input_points - truth["raw"]).max() <= 0.0005 + 1e-9  # 1 mm grid
    np.testing.assert_allclose(cloud.input_points, truth["stored"], rtol=0, atol=1e-8)
    assert np.abs(cloud.points).max() < 100  # recentred: float32 consumers keep sub-mm precision
    np.testing.assert_allclose(cloud.colors, truth["colours"] / 65535.0, atol=1e-7)
    las = truth["las"]
    np.testing.assert_array_equal(cloud.fields["intensity"], las.intensity)
    np.testing.assert_array_equal(cloud.fields["classification"], las.classification)
    np.testing.assert_array_equal(cloud.fields["confidence"], las.confidence)
    np.testing.assert_array_equal(cloud.fields["tree"], las.tree)
    assert cloud.meta["format"] == ext.lower() and cloud.meta["las_scale"] == [0.001] * 3


def test_las_eight_bit_colours_and_no_colours(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    path = tmp_path / "c8.las"
    truth = make_las(path, rng, 400, eight_bit=True)
    cloud = lio.read(path)
    np.testing.assert_allclose(cloud.colors, truth["colours"] / 255.0, atol=1e-7)
    assert any("read as 8-bit" in note for note in cloud.meta["notes"])
    make_las(path, rng, 10, rgb=False)
    assert lio.read(path).colors is None


@pytest.mark.parametrize("chunk", [1, 97, 1000, 5000])
def test_iter_las_chunks(tmp_path: Path, chunk: int) -> None:
    rng = np.random.default_rng(chunk)
    path = tmp_path / "big.laz"
    truth = make_las(path, rng, 2345)
    chunks = list(lio.iter_las_chunks(path, chunk_size=chunk))
    assert all(len(c) <= chunk for c in chunks) and len(chunks) == -(-2345 // chunk)
    np.testing.assert_allclose(np.concatenate(chunks), truth["stored"], rtol=0, atol=1e-8)


def test_corrupt_laz_chunk_table(tmp_path: Path) -> None:
    """A damaged chunk count would make lazrs abort the whole process: refuse it first."""
    path = tmp_path / "bad.laz"
    make_las(path, np.random.default_rng(1), 200)
    data = bytearray(path.read_bytes())
    point_offset = int.from_bytes(data[96:100], "little")
    table = int.from_bytes(data[point_offset : point_offset + 8], "little")
    data[table + 4 : table + 8] = (1_241_513_984).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="LAZ chunk table is corrupt"):
        lio.read(path)
    data[point_offset : point_offset + 8] = (10**9).to_bytes(8, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="chunk table offset points outside the file"):
        list(lio.iter_las_chunks(path, chunk_size=10))


@pytest.mark.parametrize(
    ("mutate", "fragment"),
    [
        (lambda b: b[:200], "header too short"),
        (lambda b: b"LASF" + b"\x00" * 50, "header too short"),
        (lambda b: b"NOTLAS" + b[6:], "no 'LASF' signature"),
        (lambda b: b[: len(b) - 500], "LAS declares 300 points but the file holds only 288 (truncated?)"),
        (lambda b: b[:100] + b"\xff\xff\x00\x00" + b[104:], "65535 VLRs that do not fit"),
        (lambda b: b[:96] + (10**6).to_bytes(4, "little") + b[100:], "header sizes are inconsistent"),
    ],
    ids=["header cut", "tiny", "bad signature", "points cut", "vlr count", "point offset"],
)
def test_corrupt_las(tmp_path: Path, mutate, fragment: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "bad.las"
    make_las(path, np.random.default_rng(0), 300)
    path.write_bytes(mutate(path.read_bytes()))
    with pytest.raises(InputError) as err:
        lio.read(path)
    assert fragment in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError):
        list(lio.iter_las_chunks(path, chunk_size=50))
