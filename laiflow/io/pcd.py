"""PCD (Point Cloud Library) reading — ascii, binary, binary_compressed — and writing.

Packed ``rgb``/``rgba`` (float or uint32 bits, 0x00RRGGBB) become colours.
Fields with ``COUNT > 1`` become fields ``name_0``, ``name_1``, ...; padding
fields named ``_`` are dropped.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from typing import Any, cast

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import columns_to_cloud, decode_header, fail, parse_floats, read_bytes
from laiflow.io._writers import cloud_columns, write_table
from laiflow.io.atomic import atomic_write

__all__ = ["lzf_decompress", "read_pcd", "write_pcd"]

logger = logging.getLogger(__name__)

_MAX_HEADER_LINES = 200
_KINDS = {"F": "f", "I": "i", "U": "u"}


def _header(path: str | os.PathLike[str], data: bytes) -> tuple[dict[str, list[str]], int]:
    """Header keys (upper-case) to their words, and the offset of the data."""
    head: dict[str, list[str]] = {}
    pos = 0
    for _ in range(_MAX_HEADER_LINES):
        nl = data.find(b"\n", pos)
        if nl < 0:
            nl = len(data)
        line = decode_header(path, data[pos:nl], "PCD").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        words = line.split()
        key = words[0].upper()
        head[key] = words[1:]
        if key == "DATA":
            return head, min(pos, len(data))
        if pos > len(data):
            break
    raise fail(path, "PCD header has no DATA line (not a PCD file, or the header is truncated)")


def _layout(path: str | os.PathLike[str], head: dict[str, list[str]]) -> tuple[np.dtype, int, str]:
    """Structured dtype of one point, the number of points and the DATA kind."""
    names = head.get("FIELDS")
    if not names:
        raise fail(path, "PCD header has no FIELDS line")
    n = len(names)
    sizes, types = head.get("SIZE", []), head.get("TYPE", [])
    counts = head.get("COUNT", ["1"] * n)
    if not (len(sizes) == len(types) == len(counts) == n):
        raise fail(
            path,
            f"PCD header lists {n} FIELDS but {len(sizes)} SIZE, {len(types)} TYPE and {len(counts)} COUNT entries",
        )
    parts: list[tuple[Any, ...]] = []
    for i, (name, size, kind, count) in enumerate(zip(names, sizes, types, counts, strict=True)):
        if (
            kind.upper() not in _KINDS
            or size not in ("1", "2", "4", "8")
            or (kind.upper() == "F" and size not in ("4", "8"))
        ):
            raise fail(path, f"PCD field {name!r} has unsupported TYPE {kind} SIZE {size}")
        if not count.isdigit() or int(count) < 1:
            raise fail(path, f"PCD field {name!r} has bad COUNT {count!r}")
        key = f"_pad{i}" if name == "_" else name
        if any(key == p[0] for p in parts):
            raise fail(path, f"PCD header lists field {name!r} twice")
        code = "<" + _KINDS[kind.upper()] + size
        parts.append((key, code, (int(count),)) if int(count) > 1 else (key, code))
    try:
        width = int(head.get("WIDTH", ["0"])[0])
        height = int(head.get("HEIGHT", ["1"])[0])
        points = int(head["POINTS"][0]) if "POINTS" in head else width * height
    except (ValueError, IndexError):
        raise fail(path, "PCD header WIDTH/HEIGHT/POINTS are not integers") from None
    if points < 0:
        raise fail(path, f"PCD header declares a negative number of points ({points})")
    kind = (head.get("DATA") or [""])[0].lower()
    if kind not in ("ascii", "binary", "binary_compressed"):
        raise fail(path, f"PCD DATA {kind!r} is not ascii, binary or binary_compressed")
    return np.dtype(parts), points, kind


def lzf_decompress(src: bytes, size: int) -> bytes:
    """Decompress LZF data (liblzf format) to exactly ``size`` bytes.

    Raises
    ------
    ValueError
        If ``src`` is not valid LZF data of that size.
    """
    out = bytearray(size)
    ip = op = 0
    n = len(src)
    try:
        while ip < n:
            ctrl = src[ip]
            ip += 1
            if ctrl < 32:  # literal run of ctrl + 1 bytes
                length = ctrl + 1
                if ip + length > n or op + length > size:
                    raise ValueError("literal run past the end")
                out[op : op + length] = src[ip : ip + length]
                ip += length
                op += length
                continue
            length = ctrl >> 5
            if length == 7:
                length += src[ip]
                ip += 1
            length += 2
            ref = op - ((ctrl & 0x1F) << 8) - src[ip] - 1
            ip += 1
            if ref < 0 or op + length > size:
                raise ValueError("back reference out of range")
            dist = op - ref
            if dist >= length:
                out[op : op + length] = out[ref : ref + length]
            else:  # overlapping copy repeats the last ``dist`` bytes
                out[op : op + length] = (bytes(out[ref:op]) * (length // dist + 1))[:length]
            op += length
    except IndexError:
        raise ValueError("LZF data ends in the middle of a token") from None
    if op != size:
        raise ValueError(f"LZF data holds {op} bytes, header says {size}")
    return bytes(out)


def _read_compressed(path: str | os.PathLike[str], data: bytes, offset: int, dtype: np.dtype, npts: int) -> np.ndarray:
    if len(data) < offset + 8:
        raise fail(path, "binary_compressed PCD is truncated (no size words after the header)")
    csize, usize = (int(v) for v in np.frombuffer(data, "<u4", 2, offset))
    if usize != npts * dtype.itemsize:
        raise fail(
            path,
            f"binary_compressed PCD: {npts} points need {npts * dtype.itemsize} bytes but the data unpacks to {usize}",
        )
    if usize > 300 * max(csize, 1):  # LZF expands at most ~132x: the sizes are corrupt
        raise fail(path, f"binary_compressed PCD sizes are corrupt ({csize} bytes cannot unpack to {usize})")
    comp = data[offset + 8 : offset + 8 + csize]
    if len(comp) < csize:
        raise fail(path, f"binary_compressed PCD is truncated ({len(comp)} of {csize} compressed bytes)")
    try:
        raw = lzf_decompress(comp, usize) if usize else b""
    except ValueError as exc:
        raise fail(path, f"binary_compressed PCD data is corrupt ({exc}); re-save it as binary or ascii") from None
    # Decompressed data is field by field (all x, then all y, ...).
    arr = np.empty(npts, dtype=dtype)
    pos = 0
    for name in dtype.names or ():
        sub = cast("Mapping[str, tuple[Any, ...]]", dtype.fields)[name][0]
        arr[name] = np.frombuffer(raw, sub.base, npts * max(1, int(np.prod(sub.shape))), pos).reshape(
            (npts, *sub.shape)
        )
        pos += npts * sub.itemsize
    return arr


def _read_ascii(path: str | os.PathLike[str], data: bytes, offset: int, dtype: np.dtype, npts: int) -> np.ndarray:
    ncols = sum(
        max(1, int(np.prod(cast("Mapping[str, tuple[Any, ...]]", dtype.fields)[n][0].shape))) for n in dtype.names or ()
    )
    first = data[:offset].count(b"\n") + 1
    values = parse_floats(path, data[offset:], ncols=ncols, nrows=npts, what="PCD point", first_line=first)
    arr = np.empty(npts, dtype=dtype)
    j = 0
    for name in dtype.names or ():
        sub = cast("Mapping[str, tuple[Any, ...]]", dtype.fields)[name][0]
        k = max(1, int(np.prod(sub.shape)))
        col = values[:, j : j + k]
        packed_int = col.size and np.isfinite(col).all() and (col == np.round(col)).all() and col.max() >= 1
        if name.lower() in ("rgb", "rgba") and sub.base == np.float32 and packed_int:
            # Some writers print packed float colours as their integer bits.
            arr[name] = np.clip(col, 0, 2**32 - 1).astype(np.uint32).view(np.float32).reshape(arr[name].shape)
        else:
            arr[name] = col.reshape(arr[name].shape)
        j += k
    return arr


def _columns(arr: np.ndarray) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {}
    for name in arr.dtype.names or ():
        if name.startswith("_pad"):
            continue
        values = arr[name]
        if name.lower() in ("rgb", "rgba") and values.ndim == 1 and values.dtype.itemsize == 4:
            bits = np.ascontiguousarray(values).view(np.uint32)
            cols["red"] = ((bits >> 16) & 0xFF).astype(np.uint8)
            cols["green"] = ((bits >> 8) & 0xFF).astype(np.uint8)
            cols["blue"] = (bits & 0xFF).astype(np.uint8)
        elif values.ndim == 2:
            cols.update(
                {f"{name}_{k}": values[:, k].astype(values.dtype.newbyteorder("=")) for k in range(values.shape[1])}
            )
        else:
            cols[name] = values.astype(values.dtype.newbyteorder("="))
    return cols


def read_pcd(path: str | os.PathLike[str]) -> Cloud:
    """Read a PCD file (ascii, binary or binary_compressed).

    Returns
    -------
    Cloud
        ``x, y, z`` as float64, packed ``rgb`` as colours, ``normal_x/y/z``
        as normals, every other field as a field. NaN points (organised
        clouds) are dropped and counted.
    """
    data = read_bytes(path)
    head, offset = _header(path, data)
    dtype, npts, kind = _layout(path, head)
    if npts == 0:
        raise fail(path, "PCD declares 0 points; the file holds no points")
    notes: list[str] = []
    if kind == "ascii":
        arr = _read_ascii(path, data, offset, dtype, npts)
    elif kind == "binary":
        held = (len(data) - offset) // dtype.itemsize
        if held < npts:
            raise fail(path, f"binary PCD declares {npts} points but the file holds only {held} (truncated?)")
        if held > npts:
            notes.append(f"ignored {len(data) - offset - npts * dtype.itemsize} bytes after the {npts} PCD points")
        arr = np.frombuffer(data, dtype, npts, offset)
    else:
        arr = _read_compressed(path, data, offset, dtype, npts)
    return columns_to_cloud(_columns(arr), path=path, fmt="pcd", notes=notes, meta={"pcd_data": kind})


def write_pcd(cloud: Cloud, path: str | os.PathLike[str], *, labels: bool = True, data: str = "binary") -> None:
    """Write ``cloud`` as PCD v0.7 (``data`` ``"binary"`` or ``"ascii"``).

    x, y, z are F 8 (double) in input coordinates; colours are packed into
    ``rgb`` (U 4, 0x00RRGGBB); normals ``normal_x/y/z``; then the fields and,
    with ``labels``, ``class``, ``leaf_id``, ``plant_id``.
    """
    if data not in ("binary", "ascii"):
        raise ValueError(f"data must be 'binary' or 'ascii', got {data!r}")
    cols = cloud_columns(cloud, labels=labels)
    if "red" in cols:
        packed = (cols.pop("red").astype(np.uint32) << 16) | (cols.pop("green").astype(np.uint32) << 8)
        packed |= cols.pop("blue").astype(np.uint32)
        cols = {"x": cols.pop("x"), "y": cols.pop("y"), "z": cols.pop("z"), "rgb": packed, **cols}
    renames = {"nx": "normal_x", "ny": "normal_y", "nz": "normal_z"}
    cols = {renames.get(k, k): v for k, v in cols.items()}
    dtype = np.dtype([(k, "<" + v.dtype.str[1:]) for k, v in cols.items()])
    kinds = {"f": "F", "i": "I", "u": "U"}
    header = [
        "# .PCD v0.7 - Point Cloud Data file format (written by laiflow)",
        "VERSION 0.7",
        "FIELDS " + " ".join(cols),
        "SIZE " + " ".join(str(v.dtype.itemsize) for v in cols.values()),
        "TYPE " + " ".join(kinds[v.dtype.kind] for v in cols.values()),
        "COUNT " + " ".join("1" for _ in cols),
        f"WIDTH {len(cloud)}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {len(cloud)}",
        f"DATA {data}",
    ]
    with atomic_write(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        if data == "binary":
            arr = np.empty(len(cloud), dtype=dtype)
            for k, v in cols.items():
                arr[k] = v
            f.write(arr.tobytes())
        else:
            write_table(f, cols, delimiter=" ")
