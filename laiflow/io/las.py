"""LAS / LAZ reading via laspy (LAZ through the lazrs backend)."""

from __future__ import annotations

import logging
import os
import struct
from collections.abc import Iterator

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import check_file, columns_to_cloud, describe, fail

__all__ = ["iter_las_chunks", "read_las"]

logger = logging.getLogger(__name__)

_KEEP = ("intensity", "classification")


def _laspy(path: str | os.PathLike[str]):  # type: ignore[no-untyped-def]
    try:
        import laspy
    except ImportError:  # pragma: no cover - laspy is a dependency
        raise fail(path, "reading LAS/LAZ needs laspy: pip install 'laspy[lazrs]'") from None
    return laspy


def _explain(path: str | os.PathLike[str], exc: Exception) -> Exception:
    text = describe(exc)
    if "LazBackend" in text or "laz backend" in text.lower():
        return fail(path, "reading LAZ needs the lazrs backend: pip install 'laspy[lazrs]'")
    return fail(path, f"not a readable LAS/LAZ file ({text}); the file may be truncated or corrupt")


def _check_header(path: str | os.PathLike[str]) -> None:
    """Sanity-check the LAS public header before laspy sees it.

    laspy trusts the VLR and point counts of the header; a damaged count can
    make it loop or allocate gigabytes on a tiny file.
    """
    size = check_file(path).stat().st_size
    with open(path, "rb") as f:
        head = f.read(375)
    if len(head) < 227 or not head.startswith(b"LASF"):
        raise fail(path, "not a LAS/LAZ file (no 'LASF' signature or header too short)")
    minor = head[25]
    header_size, point_offset, n_vlrs, fmt_id, record, n_points = struct.unpack_from("<HIIBHI", head, 94)
    if minor >= 4 and len(head) >= 255:
        evlr_start, n_evlrs, n_points14 = struct.unpack_from("<QIQ", head, 235)
        n_points = max(n_points, n_points14)
        if n_evlrs and (evlr_start > size or n_evlrs * 60 > size - evlr_start):
            raise fail(
                path, f"LAS header declares {n_evlrs} extended VLRs that the file cannot hold (corrupt or truncated)"
            )
    if header_size < 227 or point_offset > size or point_offset < header_size:
        raise fail(path, "LAS header sizes are inconsistent (corrupt or truncated file)")
    if n_vlrs * 54 > point_offset - header_size:
        raise fail(path, f"LAS header declares {n_vlrs} VLRs that do not fit before the points (corrupt header)")
    held = size - point_offset
    compressed = bool(fmt_id & 0xC0)
    if not compressed and record and n_points * record > held:
        raise fail(path, f"LAS declares {n_points} points but the file holds only {held // record} (truncated?)")
    if compressed and n_points * record > 1000 * max(held, 1):
        raise fail(
            path, f"LAZ declares {n_points} points, far more than {held} compressed bytes can hold (corrupt header)"
        )
    if compressed and n_points:
        _check_chunk_table(path, size, point_offset, n_points)


def _check_chunk_table(path: str | os.PathLike[str], size: int, point_offset: int, n_points: int) -> None:
    """A LAZ chunk table claiming more chunks than points makes lazrs abort the process."""
    with open(path, "rb") as f:
        f.seek(point_offset)
        raw = f.read(8)
        table = struct.unpack("<q", raw)[0] if len(raw) == 8 else -2
        if table == -1 and size >= 8:  # written while streaming: the offset is in the last 8 bytes
            f.seek(size - 8)
            table = struct.unpack("<q", f.read(8))[0]
        if not point_offset + 8 <= table <= size - 8:
            raise fail(path, "LAZ chunk table offset points outside the file (truncated or corrupt)")
        f.seek(table)
        version, n_chunks = struct.unpack("<II", f.read(8))
    if version != 0 or n_chunks > n_points or n_chunks > size:
        raise fail(path, f"LAZ chunk table is corrupt (version {version}, {n_chunks} chunks for {n_points} points)")


def _scaled_xyz(points) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.column_stack([np.asarray(points.x, dtype=np.float64), np.asarray(points.y, dtype=np.float64),
                            np.asarray(points.z, dtype=np.float64)])  # fmt: skip


def read_las(path: str | os.PathLike[str]) -> Cloud:
    """Read a LAS or LAZ file.

    Returns
    -------
    Cloud
        Scaled coordinates (``scale * X + offset``, float64, recentred),
        RGB divided by 65535 (or by 255 when the 16-bit channels hold only
        8-bit values), and ``intensity``, ``classification`` and every extra
        dimension as fields.
    """
    laspy = _laspy(path)
    _check_header(path)
    try:
        las = laspy.read(os.fspath(path))
        dims = set(las.point_format.dimension_names)
        columns: dict[str, np.ndarray] = {}
        xyz = _scaled_xyz(las)
        columns.update(x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2])
        if {"red", "green", "blue"} <= dims:
            for c in ("red", "green", "blue"):
                columns[c] = np.asarray(las[c], dtype=np.uint16)
        for name in _KEEP:
            if name in dims:
                columns[name] = np.array(las[name])
        for name in las.point_format.extra_dimension_names:
            values = np.array(las[name])
            if values.ndim == 2:
                columns.update({f"{name}_{k}": values[:, k] for k in range(values.shape[1])})
            else:
                columns[name] = values
        header = las.header
        meta = {
            "las_version": f"{header.version.major}.{header.version.minor}",
            "las_point_format": int(las.point_format.id),
            "las_scale": [float(v) for v in header.scales],
            "las_offset": [float(v) for v in header.offsets],
        }
    except Exception as exc:  # laspy raises many types for damaged files
        raise _explain(path, exc) from exc
    fmt = "laz" if str(path).lower().endswith(".laz") else "las"
    notes: list[str] = []
    if len(xyz) != int(header.point_count):
        notes.append(f"LAS header says {header.point_count} points, read {len(xyz)}")
    return columns_to_cloud(columns, path=path, fmt=fmt, notes=notes, meta=meta)


def iter_las_chunks(path: str | os.PathLike[str], *, chunk_size: int = 1_000_000) -> Iterator[np.ndarray]:
    """Stream the scaled coordinates of a LAS/LAZ file in chunks.

    Parameters
    ----------
    path : str or path-like
    chunk_size : int
        Points per chunk (the last chunk may be shorter).

    Yields
    ------
    (M, 3) ndarray of float64
        Input coordinates (not recentred), ``M <= chunk_size``.
    """
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    laspy = _laspy(path)
    _check_header(path)
    try:
        reader = laspy.open(os.fspath(path))
    except Exception as exc:
        raise _explain(path, exc) from exc
    with reader:
        chunks = reader.chunk_iterator(chunk_size)
        while True:
            try:
                points = next(chunks)
            except StopIteration:
                return
            except Exception as exc:
                raise _explain(path, exc) from exc
            if len(points) == 0:
                return
            yield _scaled_xyz(points)
