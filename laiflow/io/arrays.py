"""NumPy ``.npy`` / ``.npz`` point files.

NPY: an ``(N, 3)`` or ``(N, >=3)`` numeric array (columns after the third
become fields ``col3``, ``col4``, ...), or a structured array with ``x, y, z``
fields (other fields as in PLY). NPZ: ``points`` or ``xyz`` (N, 3), optional
``colors``/``colours``/``rgb`` (N, 3), ``normals`` (N, 3) and any other
(N,) arrays as fields.
"""

from __future__ import annotations

import logging
import os

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import check_file, colours_to_unit, columns_to_cloud, describe, fail, make_cloud
from laiflow.io._writers import cloud_columns
from laiflow.io.atomic import atomic_write

__all__ = ["read_npy", "read_npz", "write_npz"]

logger = logging.getLogger(__name__)

_POINT_KEYS = ("points", "xyz")
_COLOUR_KEYS = ("colors", "colours", "rgb")


_MAGIC = {b"\x93NUMPY": "NPY", b"PK\x03\x04": "NPZ"}


def _load(path: str | os.PathLike[str], what: str):  # type: ignore[no-untyped-def]
    with check_file(path).open("rb") as f:
        head = f.read(6)
    kind = next((k for magic, k in _MAGIC.items() if head.startswith(magic)), None)
    if kind is None:
        raise fail(path, f"not a readable {what} file (no NPY/NPZ signature); check the file or pass format=")
    if kind != what:
        raise fail(path, f"is an {kind} file, not {what}; pass format='{kind.lower()}'")
    try:
        return np.load(os.fspath(path), allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise fail(path, f"{what} holds Python objects (pickled); save plain numeric arrays") from None
        raise fail(path, f"not a readable {what} file ({describe(exc)})") from None
    except Exception as exc:  # numpy's header parser raises SyntaxError, TokenError, ...
        raise fail(path, f"not a readable {what} file ({describe(exc)}); it may be truncated or corrupt") from None


def read_npy(path: str | os.PathLike[str]) -> Cloud:
    """Read a ``.npy`` array of points (see module docstring)."""
    arr = _load(path, "NPY")
    if arr.dtype.names:
        flat = arr.reshape(-1)
        cols = {}
        for name in arr.dtype.names:
            sub = flat[name]
            if sub.ndim == 1 and sub.dtype.kind in "biuf":
                cols[name] = np.ascontiguousarray(sub)
        return columns_to_cloud(cols, path=path, fmt="npy", notes=[])
    if arr.ndim != 2 or arr.shape[1] < 3 or arr.dtype.kind not in "iuf":
        raise fail(
            path, f"NPY array has shape {arr.shape} and dtype {arr.dtype}; expected a numeric (N, 3) or (N, >=3) array"
        )
    fields = {f"col{j}": arr[:, j] for j in range(3, arr.shape[1])}
    return make_cloud(arr[:, :3], fields=fields, path=path, fmt="npy", notes=[])


def read_npz(path: str | os.PathLike[str]) -> Cloud:
    """Read a ``.npz`` archive of per-point arrays (see module docstring)."""
    archive = _load(path, "NPZ")
    try:
        with archive:
            arrays = {k: archive[k] for k in archive.files}
    except Exception as exc:  # zipfile, zlib and numpy's header parser raise many types
        raise fail(path, f"NPZ archive is damaged ({describe(exc)})") from None
    key = next((k for k in _POINT_KEYS if k in arrays), None)
    if key is None:
        raise fail(path, f"NPZ has no 'points' or 'xyz' array (keys: {', '.join(arrays) or 'none'})")
    points = arrays.pop(key)
    if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind not in "iuf":
        raise fail(path, f"NPZ '{key}' has shape {points.shape} and dtype {points.dtype}; expected numeric (N, 3)")
    n = len(points)
    notes: list[str] = []
    colors = normals = None
    ckey = next((k for k in _COLOUR_KEYS if k in arrays), None)
    if ckey is not None:
        c = arrays.pop(ckey)
        if c.shape != (n, 3):
            raise fail(path, f"NPZ '{ckey}' has shape {c.shape}; expected ({n}, 3)")
        colors = colours_to_unit(c, name="npz", notes=notes)
    if "normals" in arrays:
        normals = arrays.pop("normals")
        if normals.shape != (n, 3):
            raise fail(path, f"NPZ 'normals' has shape {normals.shape}; expected ({n}, 3)")
    fields = {}
    for k, v in arrays.items():
        if v.shape == (n,) and v.dtype.kind in "biuf":
            fields[k] = v
        else:
            notes.append(f"NPZ array '{k}' with shape {v.shape} is not per-point: ignored")
    return make_cloud(points, colors=colors, normals=normals, fields=fields, path=path, fmt="npz", notes=notes)


def write_npz(cloud: Cloud, path: str | os.PathLike[str], *, labels: bool = True) -> None:
    """Write ``cloud`` as a compressed ``.npz``.

    ``points`` (N, 3) float64 in input coordinates, ``colors`` (N, 3)
    float32 in [0, 1] and ``normals`` if present, every field under its own
    name, and ``class``, ``leaf_id``, ``plant_id`` when ``labels``.
    """
    arrays: dict[str, np.ndarray] = {"points": cloud.input_points}
    if cloud.colors is not None:
        arrays["colors"] = cloud.colors
    if cloud.normals is not None:
        arrays["normals"] = cloud.normals
    reserved = set(_POINT_KEYS) | set(_COLOUR_KEYS) | {"normals"}
    for name, col in cloud_columns(cloud, labels=labels).items():
        if name not in ("x", "y", "z", "red", "green", "blue", "nx", "ny", "nz") and name not in reserved:
            arrays[name] = col
    with atomic_write(path, "wb") as f:
        np.savez_compressed(f, **arrays)  # type: ignore[arg-type]
