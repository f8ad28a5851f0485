"""NPY / NPZ point files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import laiflow.io as lio
from laiflow.cloud import Cloud
from laiflow.errors import InputError


@pytest.mark.parametrize("ncols", [3, 4, 7])
@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int32])
def test_npy_plain_arrays(tmp_path: Path, ncols: int, dtype: type) -> None:
    rng = np.random.default_rng(ncols)
    arr = (rng.normal(size=(57, ncols)) * 100).astype(dtype)
    path = tmp_path / "a.NPY"
    with path.open("wb") as f:
        np.save(f, arr)
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points, arr[:, :3].astype(np.float64))
    assert sorted(cloud.fields) == [f"col{j}" for j in range(3, ncols)]
    for j in range(3, ncols):
        np.testing.assert_array_equal(cloud.fields[f"col{j}"], arr[:, j])


def test_npy_structured(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    arr = np.zeros(
        40, dtype=[("x", "f8"), ("y", "f8"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("t", "i2")]
    )
    for name in ("x", "y", "z"):
        arr[name] = rng.normal(size=40)
    for name in ("red", "green", "blue"):
        arr[name] = rng.integers(0, 256, 40)
    arr["t"] = np.arange(40)
    path = tmp_path / "s.npy"
    np.save(path, arr)
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points[:, 2], arr["z"].astype(np.float64))
    np.testing.assert_allclose(cloud.colors[:, 1], arr["green"] / 255.0, atol=1e-7)
    np.testing.assert_array_equal(cloud.fields["t"], np.arange(40))


def test_npz_keys_and_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    n = 80
    pts = rng.normal(size=(n, 3)) + [4e5, 0, 0]
    path = tmp_path / "c.npz"
    np.savez(path, xyz=pts, rgb=rng.integers(0, 256, (n, 3)).astype(np.uint8), normals=rng.normal(size=(n, 3)),
             w=rng.random(n), meta=np.arange(3))  # fmt: skip
    cloud = lio.read(path)
    np.testing.assert_allclose(cloud.input_points, pts, rtol=0, atol=2 * np.spacing(4e5))
    assert set(cloud.fields) == {"w"} and cloud.normals is not None and cloud.colors is not None
    assert any("'meta'" in note for note in cloud.meta["notes"])
    cloud.cls[:] = 2
    out = tmp_path / "w.npz"
    lio.write(cloud, out)
    back = lio.read(out)
    np.testing.assert_array_equal(back.input_points, cloud.input_points)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_array_equal(back.normals, cloud.normals)
    np.testing.assert_array_equal(back.fields["w"], cloud.fields["w"])
    np.testing.assert_array_equal(back.fields["class"], np.full(n, 2))


def _npz(tmp_path: Path, **arrays: np.ndarray) -> bytes:
    p = tmp_path / "tmp.npz"
    np.savez(p, **arrays)
    return p.read_bytes()


def _npy(tmp_path: Path, arr: np.ndarray, **kw: bool) -> bytes:
    p = tmp_path / "tmp.npy"
    np.save(p, arr, **kw)
    return p.read_bytes()


@pytest.mark.parametrize(
    ("ext", "make", "fragment"),
    [
        ("npy", lambda t: _npy(t, np.zeros((5, 2))), "expected a numeric (N, 3)"),
        ("npy", lambda t: _npy(t, np.array([{"a": 1}], dtype=object), allow_pickle=True), "pickled"),
        ("npy", lambda t: _npy(t, np.zeros((9, 3)))[:-20], "not a readable NPY file"),
        ("npy", lambda t: _npy(t, np.zeros((0, 3))), "holds no points"),
        ("npy", lambda t: b"hello world", "not a readable NPY file (no NPY/NPZ signature)"),
        ("npz", lambda t: _npy(t, np.zeros((3, 3))), "is an NPY file, not NPZ; pass format='npy'"),
        ("npz", lambda t: _npz(t, pts=np.zeros((3, 3))), "no 'points' or 'xyz' array"),
        ("npz", lambda t: _npz(t, points=np.zeros((3, 3)), colors=np.zeros((2, 3))), "expected (3, 3)"),
        ("npz", lambda t: _npz(t, points=np.zeros((3, 3)))[:-30], "NPZ"),
        ("npy", lambda t: _npz(t, points=np.zeros((3, 3))), "is an NPZ file, not NPY; pass format='npz'"),
    ],
)
def test_corrupt_arrays(tmp_path: Path, ext: str, make, fragment: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / f"bad.{ext}"
    path.write_bytes(make(tmp_path))
    with pytest.raises(InputError) as err:
        lio.read(path)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_npy_nan_rows(tmp_path: Path) -> None:
    arr = np.arange(15, dtype=float).reshape(5, 3)
    arr[2, 1] = np.nan
    np.save(tmp_path / "n.npy", arr)
    cloud = lio.read(tmp_path / "n.npy")
    assert len(cloud) == 4 and cloud.meta["n_dropped_nonfinite"] == 1
    assert isinstance(cloud, Cloud)
