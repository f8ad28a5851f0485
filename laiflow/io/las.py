"""LAS / LAZ reading via laspy (LAZ through the lazrs backend)."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import check_file, columns_to_cloud, fail

__all__ = ["read_las", "iter_las_chunks"]

logger = logging.getLogger(__name__)

_KEEP = ("intensity", "classification")


def _laspy(path: str | os.PathLike[str]):  # type: ignore[no-untyped-def]
    try:
        import laspy
    except ImportError:  # pragma: no cover - laspy is a dependency
        raise fail(path, "reading LAS/LAZ needs laspy: pip install 'laspy[lazrs]'") from None
    return laspy


def _explain(path: str | os.PathLike[str], exc: Exception) -> Exception:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if "LazBackend" in text or "laz backend" in text.lower():
        return fail(path, "reading LAZ needs the lazrs backend: pip install 'laspy[lazrs]'")
    return fail(path, f"not a readable LAS/LAZ file ({text}); the file may be truncated or corrupt")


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
    check_file(path)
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
    check_file(path)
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
