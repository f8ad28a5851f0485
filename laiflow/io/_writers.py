"""The per-point columns every writer stores, in one order with storable dtypes."""

from __future__ import annotations

import logging
import re
from typing import IO

import numpy as np

from laiflow.cloud import Cloud

logger = logging.getLogger(__name__)

LABEL_COLUMNS = ("class", "leaf_id", "plant_id")
_RESERVED = ("x", "y", "z", "red", "green", "blue", "nx", "ny", "nz")


def storable(values: np.ndarray) -> np.ndarray | None:
    """``values`` as a 1-byte..4-byte int or float32/float64 array, or ``None`` if not numeric.

    PLY and PCD have no 64-bit integers: int64 that fits int32 becomes int32,
    else float64 (exact up to 2**53).
    """
    v = np.asarray(values)
    if v.dtype == np.bool_:
        return v.astype(np.uint8)
    if v.dtype.kind in "iu":
        if v.dtype.itemsize <= 4:
            return v
        for target in (np.int32, np.uint32):
            info = np.iinfo(target)
            if v.size == 0 or (v.min() >= info.min and v.max() <= info.max):
                return v.astype(target)
        return v.astype(np.float64)
    if v.dtype.kind == "f":
        return v.astype(np.float32) if v.dtype.itemsize <= 4 else v.astype(np.float64)
    return None


def safe_name(name: str) -> str:
    """A field name usable as a PLY/PCD property and CSV column (no spaces or commas)."""
    cleaned = re.sub(r"[^0-9A-Za-z_.\-]", "_", str(name))
    return cleaned or "field"


def cloud_columns(cloud: Cloud, *, labels: bool = True) -> dict[str, np.ndarray]:
    """Named (N,) columns of ``cloud`` for writing.

    Order: ``x, y, z`` (float64, input coordinates), ``red, green, blue``
    (uint8) if coloured, ``nx, ny, nz`` (float32) if normals, the fields,
    then ``class`` (uint8), ``leaf_id``, ``plant_id`` (int32) when ``labels``.
    Fields whose names clash with these columns, or that are not numeric,
    are left out (logged).
    """
    pts = cloud.input_points
    cols: dict[str, np.ndarray] = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    if cloud.colors is not None:
        rgb = np.round(np.clip(cloud.colors, 0.0, 1.0) * 255.0).astype(np.uint8)
        cols.update(red=rgb[:, 0], green=rgb[:, 1], blue=rgb[:, 2])
    if cloud.normals is not None:
        nrm = cloud.normals.astype(np.float32)
        cols.update(nx=nrm[:, 0], ny=nrm[:, 1], nz=nrm[:, 2])
    taken = set(_RESERVED) | (set(LABEL_COLUMNS) if labels else set())
    for name, values in cloud.fields.items():
        key = safe_name(name)
        col = storable(values)
        if labels and key in LABEL_COLUMNS:
            logger.debug("field %r is replaced by the cloud's labels", name)
            continue
        if key in taken or key in cols or col is None:
            logger.warning("not writing field %r (name taken or not numeric)", name)
            continue
        cols[key] = col
    if labels:
        cols["class"] = np.asarray(cloud.cls, dtype=np.uint8)
        cols["leaf_id"] = np.asarray(cloud.leaf_id, dtype=np.int32)
        cols["plant_id"] = np.asarray(cloud.plant_id, dtype=np.int32)
    return {k: np.ascontiguousarray(v) for k, v in cols.items()}


def _strings(values: np.ndarray) -> list[str]:
    """Shortest round-trip text of each value (repr for float64, numpy's for float32)."""
    if values.dtype == np.float64:
        return [repr(v) for v in values.tolist()]
    if values.dtype.kind == "f":
        return values.astype(str).tolist()
    return [str(v) for v in values.tolist()]


def write_table(f: IO[bytes], cols: dict[str, np.ndarray], *, delimiter: str, chunk: int = 100_000) -> None:
    """Write ``cols`` as text rows to binary file ``f``.

    Floats are written with the shortest text that reads back to the same
    float64/float32 value, integers as integers. Rows are formatted in
    chunks to bound memory. The same bytes as :func:`csv.writer` writes, 1.3-1.5x
    faster; :func:`numpy.savetxt` needs one format (``%.17g``: longer text) and took
    0.9-1.3x as long (``benchmarks/library_choices.py``).
    """
    if not cols:
        return
    n = len(next(iter(cols.values())))
    for start in range(0, n, chunk):
        parts = [_strings(v[start : start + chunk]) for v in cols.values()]
        f.write(("\n".join(map(delimiter.join, zip(*parts, strict=True))) + "\n").encode("ascii"))
