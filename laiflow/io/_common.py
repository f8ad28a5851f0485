"""Helpers shared by the readers and writers: errors, number parsing, column mapping."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from laiflow.cloud import Cloud
from laiflow.errors import InputError

logger = logging.getLogger(__name__)

#: Column-name triples read as colours / normals (compared lower-case).
COLOUR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"), ("normalx", "normaly", "normalz"))
XYZ_NAMES = (("x", "y", "z"),)


def fail(path: str | os.PathLike[str], message: str) -> InputError:
    """The :class:`InputError` ``"<path>: <message>"``, on one line."""
    text = f"{os.fspath(path)}: {message}"
    return InputError(" ".join(text.split()))


def describe(exc: BaseException, *, limit: int = 120) -> str:
    """First line of an exception's message (or its type name), for one-line errors."""
    lines = str(exc).strip().splitlines()
    return lines[0][:limit] if lines else type(exc).__name__


def check_file(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a :class:`Path` after checking it is a non-empty readable file."""
    p = Path(path)
    if not p.exists():
        raise fail(path, "no such file; check the path")
    if p.is_dir():
        raise fail(path, "is a directory, not a point-cloud file; pass a file inside it")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise fail(path, f"cannot be read ({exc.strerror})") from exc
    if size == 0:
        raise fail(path, "file is empty (0 bytes)")
    return p


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """All bytes of a checked file, with OS errors as :class:`InputError`."""
    p = check_file(path)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise fail(path, f"cannot be read ({exc.strerror})") from exc


def decode_header(path: str | os.PathLike[str], raw: bytes, what: str) -> str:
    """Decode header bytes as ASCII/UTF-8 or raise a clear :class:`InputError`."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise fail(
            path,
            f"{what} header is not UTF-8 text (bad byte at offset {exc.start}); "
            f"the file is corrupt or not a {what} file",
        ) from exc


def parse_floats(
    path: str | os.PathLike[str],
    body: bytes,
    *,
    ncols: int,
    nrows: int | None = None,
    what: str = "data",
    first_line: int = 1,
) -> np.ndarray:
    """Parse whitespace-separated numbers into an ``(nrows, ncols)`` float64 array.

    Parameters
    ----------
    path : str or path-like
        For error messages.
    body : bytes
        Text with one row per line.
    ncols : int
        Values per row.
    nrows : int, optional
        Expected rows; ``None`` accepts any number of complete rows.
    what : str
        What the rows are, for error messages.
    first_line : int
        Line number of the first line of ``body`` in the file (for messages).

    Returns
    -------
    (nrows, ncols) ndarray of float64
    """
    first_line += body[: len(body) - len(body.lstrip())].count(b"\n")
    body = body.strip()
    if not body:
        values = np.empty(0)
    else:
        try:
            values = np.fromstring(body, dtype=np.float64, sep=" ")
        except ValueError:
            raise (_find_bad_row(path, body, ncols, what, first_line) or fail(path, f"{what} is not numbers")) from None
    if values.size % ncols:
        raise _find_bad_row(path, body, ncols, what, first_line) or fail(path, f"{what} has an incomplete row")
    rows = values.size // ncols
    if nrows is not None and rows != nrows:
        raise fail(
            path,
            f"{what}: expected {nrows} rows of {ncols} values but found {values.size} values "
            "(truncated file or wrong count in the header?)",
        )
    if rows and body.count(b"\n") + 1 != rows:
        # Blank lines are harmless; rows with the wrong number of values are not.
        err = _find_bad_row(path, body, ncols, what, first_line)
        if err is not None:
            raise err
    return values.reshape(rows, ncols)


def _find_bad_row(
    path: str | os.PathLike[str], body: bytes, ncols: int, what: str, first_line: int
) -> InputError | None:
    """The error for the first row that is not ``ncols`` numbers (slow path, errors only)."""
    for i, line in enumerate(body.splitlines(), start=first_line):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != ncols:
            return fail(path, f"line {i}: {what} row has {len(tokens)} values, expected {ncols}")
        try:
            [float(t) for t in tokens]
        except ValueError:
            shown = line.decode("utf-8", "replace")[:60]
            return fail(path, f"line {i}: {what} row is not numbers: {shown!r}; remove stray text")
    return None


def colours_to_unit(values: np.ndarray, *, name: str, notes: list[str]) -> np.ndarray:
    """Map colour values (N, 3) of any type to float32 in [0, 1].

    ``uint8`` is divided by 255; ``uint16`` by 65535 unless every value is
    <= 255 (8-bit data stored in 16 bits); floats are kept when <= 1, else
    treated as 0-255 (or 0-65535) with a note.
    """
    v = np.asarray(values)
    if v.size == 0:
        return v.astype(np.float32).reshape(-1, 3)
    finite = v[np.isfinite(v)] if v.dtype.kind == "f" else v
    vmax = float(finite.max()) if finite.size else 0.0
    vmin = float(finite.min()) if finite.size else 0.0
    if v.dtype == np.uint8:
        scale = 255.0
    elif v.dtype.kind in "iu":
        scale = 255.0 if vmax <= 255 else 65535.0
        if v.dtype.itemsize >= 2 and vmax <= 255 and v.dtype != np.int16:
            notes.append(f"{name}: 16-bit colours hold only 0..255 values: read as 8-bit")
    else:
        if vmax <= 1.0:
            scale = 1.0
        elif vmax <= 255.0:
            scale = 255.0
            notes.append(f"{name}: float colours above 1 read as 0..255")
        else:
            scale = 65535.0
            notes.append(f"{name}: float colours above 255 read as 0..65535")
    out = v.astype(np.float64) / scale
    if vmin < 0 or vmax > 65535:
        notes.append(f"{name}: colour values outside the valid range were clipped to [0, 1]")
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def find_triple(lower: Mapping[str, str], options: tuple[tuple[str, str, str], ...]) -> tuple[str, str, str] | None:
    for triple in options:
        if all(t in lower for t in triple):
            return (lower[triple[0]], lower[triple[1]], lower[triple[2]])
    return None


def columns_to_cloud(
    columns: Mapping[str, np.ndarray],
    *,
    path: str | os.PathLike[str],
    fmt: str,
    notes: list[str],
    meta: dict[str, Any] | None = None,
    xyz: tuple[str, str, str] | None = None,
) -> Cloud:
    """Build a :class:`Cloud` from named per-point columns.

    ``x, y, z`` (or ``xyz``) are the coordinates, ``red/green/blue`` (or
    ``r/g/b``, ``diffuse_*``) the colours, ``nx/ny/nz`` (or ``normal_*``)
    the normals; every other column becomes a field under its own name.
    """
    lower = {k.lower(): k for k in columns}
    if xyz is None:
        xyz = find_triple(lower, XYZ_NAMES)
    if xyz is None:
        raise fail(path, f"{fmt} has no x, y, z columns (found: {', '.join(columns) or 'none'})")
    meta = dict(meta or {})
    meta.setdefault("coord_dtype", np.result_type(*(np.asarray(columns[k]).dtype for k in xyz)).name)
    with np.errstate(invalid="ignore"):  # signalling NaNs (corrupt floats) become NaN rows, dropped below
        points = np.column_stack([np.asarray(columns[k], dtype=np.float64) for k in xyz])
    used = set(xyz)
    colors = None
    rgb = find_triple(lower, COLOUR_NAMES)
    if rgb is not None:
        stacked = np.column_stack([np.asarray(columns[k]) for k in rgb])
        colors = colours_to_unit(stacked, name=fmt, notes=notes)
        used.update(rgb)
    normals = None
    nrm = find_triple(lower, NORMAL_NAMES)
    if nrm is not None:
        normals = np.column_stack([np.asarray(columns[k], dtype=np.float32) for k in nrm])
        used.update(nrm)
    fields = {k: np.ascontiguousarray(v) for k, v in columns.items() if k not in used}
    said = [f"{', '.join(xyz)} as x, y, z"]
    said += [f"{', '.join(t)} as {what}" for what, t in (("RGB", rgb), ("normals", nrm)) if t is not None]
    if fields:
        said.append(f"{', '.join(fields)} as per-point field" + ("s" if len(fields) > 1 else ""))
    meta.setdefault("columns", f"{fmt}: read " + "; ".join(said))
    return make_cloud(points, colors=colors, normals=normals, fields=fields, path=path, fmt=fmt, notes=notes, meta=meta)


def make_cloud(
    points: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    fields: dict[str, np.ndarray] | None = None,
    path: str | os.PathLike[str],
    fmt: str,
    notes: list[str],
    meta: dict[str, Any] | None = None,
) -> Cloud:
    """:meth:`Cloud.from_input` plus the reader facts; zero points is an :class:`InputError`.

    ``meta["coord_dtype"]`` records the stored type of the coordinates (float32 files
    are quantised, see :func:`laiflow.cloud.coordinate_step`).
    """
    coord_dtype = np.asarray(points).dtype.name
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise fail(path, f"{fmt} file holds no points")
    info = dict(meta or {})
    info["format"] = fmt
    info.setdefault("coord_dtype", coord_dtype)
    info["notes"] = list(notes)
    cloud = Cloud.from_input(points, colors=colors, normals=normals, fields=fields, source=os.fspath(path), meta=info)
    if len(cloud) == 0:
        raise fail(path, f"{fmt} file holds {len(points)} points but none has finite x, y, z")
    if cloud.meta["n_dropped_nonfinite"]:
        cloud.meta["notes"].append(
            f"dropped {cloud.meta['n_dropped_nonfinite']} of {len(points)} points with NaN/Inf coordinates"
        )
    for note in cloud.meta["notes"]:  # debug: laiflow.run says each note once, as a warning of stage "read"
        logger.debug("%s: %s", os.fspath(path), note)
    return cloud
