"""Format dispatch, file-level errors, the read() safety net and atomic writes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import laiflow.io as lio
from laiflow.cloud import Cloud
from laiflow.errors import InputError, UsageError
from laiflow.io.atomic import atomic_write, atomic_write_json, atomic_write_text


def _cloud(n: int = 20, seed: int = 0) -> Cloud:
    rng = np.random.default_rng(seed)
    return Cloud.from_input(rng.normal(size=(n, 3)), colors=rng.random((n, 3)))


@pytest.mark.parametrize("name", ["a.PLY", "a.Pcd", "a.CSV", "a.npz"])
def test_extension_case_insensitive_and_meta_format(tmp_path: Path, name: str) -> None:
    cloud = _cloud()
    path = tmp_path / name
    lio.write(cloud, path)
    back = lio.read(path)
    np.testing.assert_array_equal(back.points, cloud.points)
    assert back.meta["format"] == path.suffix.lower().lstrip(".")
    assert back.source == str(path) and isinstance(back.meta["notes"], list)


def test_format_override(tmp_path: Path) -> None:
    path = tmp_path / "scan.dat"
    path.write_text("1 2 3\n4 5 6\n")
    with pytest.raises(InputError, match=r"extension '\.dat' is not a point-cloud format.*pass format="):
        lio.read(path)
    np.testing.assert_array_equal(lio.read(path, format="XYZ").points, [[1, 2, 3], [4, 5, 6]])
    lio.write(_cloud(), tmp_path / "out.bin", format="ply")
    assert lio.read(tmp_path / "out.bin", format=".ply").meta["format"] == "ply"
    with pytest.raises(UsageError, match="unknown read format 'dwg'"):
        lio.read(path, format="dwg")


@pytest.mark.parametrize("ext", sorted(lio.READ_FORMATS))
def test_missing_directory_empty_for_every_format(tmp_path: Path, ext: str) -> None:
    with pytest.raises(InputError, match="no such file"):
        lio.read(tmp_path / f"nope.{ext}")
    folder = tmp_path / f"folder.{ext}"
    folder.mkdir()
    with pytest.raises(InputError, match="is a directory"):
        lio.read(folder)
    empty = tmp_path / f"empty.{ext}"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match=r"file is empty \(0 bytes\)"):
        lio.read(empty)
    junk = tmp_path / f"junk.{ext}"
    junk.write_bytes(bytes(range(256)) * 3)
    with pytest.raises(InputError) as err:
        lio.read(junk)
    assert str(err.value).startswith(f"{junk}: ") and "\n" not in str(err.value)


def test_e57_needs_optional_extra(tmp_path: Path) -> None:
    path = tmp_path / "scan.e57"
    path.write_bytes(b"ASTM-E57" + b"\x00" * 100)
    try:
        import pye57  # noqa: F401
    except ImportError:
        with pytest.raises(InputError, match=r"reading E57 needs the optional extra: pip install 'laiflow\[e57\]'"):
            lio.read(path)
    else:
        with pytest.raises(InputError, match="not a readable E57 file"):
            lio.read(path)


def test_read_safety_net_turns_reader_bugs_into_input_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "x.ply"
    path.write_bytes(b"ply\n")

    def broken(p: object) -> Cloud:
        raise IndexError("index 7 is out of bounds\nsecond line")

    monkeypatch.setitem(lio.READ_FORMATS, "ply", broken)
    with pytest.raises(InputError) as err:
        lio.read(path)
    assert str(err.value) == f"{path}: cannot be read as PLY (index 7 is out of bounds); the file may be corrupt"


def test_write_refuses_json_and_unknown(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="JSON is not a point-cloud format"):
        lio.write(_cloud(), tmp_path / "c.json")
    with pytest.raises(UsageError, match=r"cannot write '\.obj' files"):
        lio.write(_cloud(), tmp_path / "c.obj")
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_keeps_old_file_on_failure(tmp_path: Path) -> None:
    path = tmp_path / "result.json"
    atomic_write_json(path, {"lai": 2.5})
    with pytest.raises(RuntimeError):
        with atomic_write(path) as f:
            f.write("{half")
            raise RuntimeError("boom")
    assert json.loads(path.read_text()) == {"lai": 2.5}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]  # no temp left behind
    with pytest.raises(ValueError):
        atomic_write_json(path, {"lai": float("nan")})
    assert json.loads(path.read_text()) == {"lai": 2.5}
    assert path.read_text() == '{\n  "lai": 2.5\n}\n'
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def test_atomic_write_text_binary_and_failed_cloud_write(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    atomic_write_text(tmp_path / "a.txt", "héllo\n")
    assert (tmp_path / "a.txt").read_text(encoding="utf-8") == "héllo\n"
    with atomic_write(tmp_path / "b.bin", "wb") as f:
        f.write(b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    good = tmp_path / "seg.csv"
    lio.write(_cloud(), good)
    before = good.read_bytes()

    def dies_half_way(f, cols, *, delimiter):  # type: ignore[no-untyped-def]
        f.write(b"1,2,3\n")
        raise OSError("disk full")

    monkeypatch.setattr("laiflow.io.text.write_table", dies_half_way)
    with pytest.raises(OSError, match="disk full"):
        lio.write(_cloud(50, seed=3), good)
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin", "seg.csv"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_e57_scans_merged_with_a_stand_in_pye57(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The E57 adapter logic, with a stand-in for pye57 (not installed here)."""
    import sys
    import types

    rng = np.random.default_rng(6)
    scans = []
    for n in (30, 45):
        xyz = rng.normal(size=(n, 3)) + [7e5, 4e6, 10]
        scans.append({"cartesianX": xyz[:, 0], "cartesianY": xyz[:, 1], "cartesianZ": xyz[:, 2],
                      "colorRed": rng.integers(0, 256, n).astype(np.uint8),
                      "colorGreen": rng.integers(0, 256, n).astype(np.uint8),
                      "colorBlue": rng.integers(0, 256, n).astype(np.uint8), "intensity": rng.random(n)})  # fmt: skip

    class FakeE57:
        scan_count = len(scans)

        def __init__(self, path: str) -> None:
            self.path = path

        def read_scan(self, i: int, **kwargs: bool) -> dict:
            assert kwargs["transform"] and kwargs["ignore_missing_fields"]
            return scans[i]

    monkeypatch.setitem(sys.modules, "pye57", types.SimpleNamespace(E57=FakeE57))
    path = tmp_path / "site.e57"
    path.write_bytes(b"ASTM-E57")
    cloud = lio.read(path)
    expected = np.concatenate([np.column_stack([s["cartesianX"], s["cartesianY"], s["cartesianZ"]]) for s in scans])
    np.testing.assert_allclose(cloud.input_points, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cloud.colors[:, 0], np.concatenate([s["colorRed"] for s in scans]) / 255, atol=1e-7)
    np.testing.assert_array_equal(cloud.fields["intensity"], np.concatenate([s["intensity"] for s in scans]))
    assert cloud.meta["format"] == "e57" and "E57 holds 2 scans: merged" in cloud.meta["notes"]
