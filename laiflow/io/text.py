"""Delimited text point files: XYZ, TXT, CSV, PTS (reading) and CSV (writing).

Columns are separated by whitespace, commas, semicolons (a comma is then the
decimal mark) or tabs. A first line with words is a header naming the
columns (a leading ``#`` or ``//`` is allowed). Without a header the first
three columns are x, y, z and the others are guessed and the guess is put in
``meta["notes"]`` (one line, with the header line that reads the file the same
way): unit-length triples are normals, triples of 0..255 integers or 0..1
fractions are RGB, a 4th integer column is ``label``, the rest are ``col3``,
``col4``, ... (0-based column index). ``meta["columns"]`` says in one line which
columns were read as what (logged at info level).
"""

from __future__ import annotations

import logging
import os
from typing import cast

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import (
    COLOUR_NAMES,
    NORMAL_NAMES,
    decode_header,
    fail,
    make_cloud,
    parse_floats,
    read_bytes,
)
from laiflow.io._writers import cloud_columns, write_table
from laiflow.io.atomic import atomic_write

__all__ = ["read_text", "write_csv"]

logger = logging.getLogger(__name__)

_COMMENT = (b"#", b"//", b"%")
_MAX_LEAD_LINES = 100


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _split(line: bytes, sep: bytes | None) -> list[bytes]:
    if sep is None:
        return line.split()
    tokens = [t.strip() for t in line.split(sep)]
    return [t.replace(b",", b".") for t in tokens] if sep == b";" else tokens


def _separator(line: bytes) -> bytes | None:
    if b";" in line:
        return b";"
    if b"," in line:
        return b","
    return None


def _names(path: str | os.PathLike[str], raw: bytes, sep: bytes | None) -> list[str]:
    text = decode_header(path, raw, "text")
    words = text.split() if sep is None else text.split(sep.decode())
    return [w.strip().strip("\"'").strip() for w in words]


def _lead(path: str | os.PathLike[str], data: bytes) -> tuple[list[str] | None, int, bytes | None, int, list[str]]:
    """Find the first data row.

    Returns the header names (or None), the byte offset and line number of
    the first data row, its separator and notes.
    """
    pos, lineno, notes = 0, 0, []
    header: tuple[bytes, bytes | None] | None = None
    header_is_comment = False
    for _ in range(_MAX_LEAD_LINES):
        if pos >= len(data):
            break
        nl = data.find(b"\n", pos)
        nl = len(data) if nl < 0 else nl
        line = data[pos:nl].strip()
        lineno += 1
        start, pos = pos, nl + 1
        if not line:
            continue
        comment = line.startswith(_COMMENT)
        bare = line.lstrip(b"#/% \t") if comment else line
        sep = _separator(bare)
        tokens = _split(bare, sep)
        numeric = all(_is_number(t) for t in tokens if t)
        if comment:
            if not numeric and header is None and len(tokens) >= 3:
                header, header_is_comment = (bare, sep), True  # "# x y z r g b", "//X,Y,Z"
            continue
        if not numeric:
            if header is None or header_is_comment:
                header, header_is_comment = (bare, sep), False
                continue
            shown = line.decode("utf-8", "replace")[:60]
            raise fail(path, f"line {lineno} is not numbers: {shown!r}; remove stray text or fix the header")
        if len(tokens) == 1 and float(tokens[0]).is_integer():
            notes.append(f"line {lineno} holds a single number (a PTS point count?): skipped")
            continue
        names = None if header is None else _names(path, *header)
        if names is not None and header_is_comment and len(names) != len(tokens):
            names = None  # a comment that is not a column header
        return names, start, sep, lineno, notes
    raise fail(path, "holds no rows of numbers (empty, header-only or not a point file)")


def _integer_valued(col: np.ndarray) -> bool:
    return bool(col.size) and bool(np.isfinite(col).all()) and bool((col == np.round(col)).all())


def _as_field(col: np.ndarray) -> np.ndarray:
    if _integer_valued(col) and np.abs(col).max() < 2**31:
        return col.astype(np.int32)
    return col


def _rgb_scale(cols: np.ndarray) -> float | None:
    """255 or 1 when the (N, 3) columns look like RGB, else None."""
    if not np.isfinite(cols).all() or cols.min() < 0:
        return None
    vmax = cols.max()
    if _integer_valued(cols):
        return 255.0 if 1 < vmax <= 255 else 1.0 if vmax <= 1 else 65535.0 if vmax <= 65535 else None
    return 1.0 if vmax <= 1 else None


def _looks_like_normals(cols: np.ndarray) -> bool:
    norms = np.linalg.norm(cols, axis=1)
    return (not _integer_valued(cols)) and bool(np.mean(np.abs(norms - 1.0) < 1e-3) >= 0.99)


def _named(values: np.ndarray, names: list[str], notes: list[str]) -> dict[str, object]:
    lower = [n.lower() for n in names]
    parts: dict[str, object] = {}
    try:
        xyz = [lower.index(k) for k in ("x", "y", "z")]
    except ValueError:
        xyz = [0, 1, 2]
        notes.append(f"header has no x, y, z columns: using {', '.join(names[:3])} as x, y, z")
    used = set(xyz)
    parts["points"] = values[:, xyz]
    roles = []
    for options, key in ((COLOUR_NAMES, "colors"), (NORMAL_NAMES, "normals")):
        for triple in options:
            if all(t in lower for t in triple):
                idx = [lower.index(t) for t in triple]
                if not used.intersection(idx):
                    parts[key] = values[:, idx]
                    used.update(idx)
                    roles.append(("RGB" if key == "colors" else "normals", idx))
                break
    if "colors" in parts:
        cols = cast(np.ndarray, parts["colors"])
        scale = _rgb_scale(cols) or float(max(255.0, np.nanmax(cols)))
        if scale == 1.0 and _integer_valued(cols) and np.nanmax(cols) <= 1:
            notes.append("RGB columns hold only 0 and 1: read as 0..1")
        parts["colors"] = np.clip(cols / scale, 0.0, 1.0)  # type: ignore[operator]
    parts["fields"] = {names[j]: _as_field(values[:, j]) for j in range(len(names)) if j not in used}
    said = [f"{', '.join(names[k] for k in xyz)} as x, y, z"]
    said += [f"{', '.join(names[k] for k in idx)} as {what}" for what, idx in roles]
    if parts["fields"]:
        named = list(cast(dict, parts["fields"]))
        said.append(f"{', '.join(named)} as per-point field" + ("s" if len(named) > 1 else ""))
    parts["said"] = "header line: read " + "; ".join(said)
    return parts


def _columns(first: int, last: int) -> str:
    return f"column {first + 1}" if first == last else f"columns {first + 1}-{last + 1}"


def _guessed(values: np.ndarray, notes: list[str], *, pts: bool) -> dict[str, object]:
    """The columns of a file without a header, guessed from their values.

    ``parts["said"]`` is one line saying which columns were read as what; when anything
    beyond x, y, z was guessed it is also a note, with the header line that reads the file
    the same way (to edit and add when a guess is wrong).
    """
    ncols = values.shape[1]
    parts: dict[str, object] = {"points": values[:, :3]}
    used = {0, 1, 2}
    read_as = {0: "columns 1-3 as x, y, z"}
    header = ["x", "y", "z"] + [""] * (ncols - 3)
    if pts and ncols in (4, 7):
        line = "PTS layout: column 4 read as intensity" + (", 5-7 as RGB 0..255" if ncols == 7 else "")
        notes.append(line)
        fields = {"intensity": _as_field(values[:, 3])}
        if ncols == 7:
            parts["colors"] = np.clip(values[:, 4:7] / (_rgb_scale(values[:, 4:7]) or 255.0), 0.0, 1.0)
        parts["fields"] = fields
        parts["said"] = line
        return parts
    i = 3
    while i + 3 <= ncols:
        triple = values[:, i : i + 3]
        if "normals" not in parts and _looks_like_normals(triple):
            parts["normals"] = triple
            read_as[i] = f"{_columns(i, i + 2)} as normals (unit vectors)"
            header[i : i + 3] = ["nx", "ny", "nz"]
        elif "colors" not in parts and (scale := _rgb_scale(triple)) in (1.0, 255.0):
            if scale == 1.0 and _integer_valued(triple):
                i += 1
                continue
            parts["colors"] = triple / scale
            rng = "0..255 integers" if scale == 255.0 else "0..1 fractions"
            read_as[i] = f"{_columns(i, i + 2)} as RGB ({rng})"
            header[i : i + 3] = ["red", "green", "blue"]
        else:
            i += 1
            continue
        used.update(range(i, i + 3))
        i += 3
    fields = {}
    for j in range(3, ncols):
        if j in used:
            continue
        integers = j == 3 and _integer_valued(values[:, j])
        name = "label" if integers else f"col{j}"
        fields[name] = _as_field(values[:, j])
        read_as[j] = f"{_columns(j, j)} as {name}" + (" (integers)" if integers else "")
        header[j] = name
    parts["fields"] = fields
    said = "no header line: read " + ", ".join(read_as[k] for k in sorted(read_as))
    if len(read_as) > 1:
        said += f"; add a header line to override (this guess as a header: '{' '.join(header)}')"
        notes.append(said)
    parts["said"] = said
    return parts


def read_text(path: str | os.PathLike[str], *, fmt: str = "xyz") -> Cloud:
    """Read a delimited text point file (``fmt`` one of xyz, txt, csv, pts).

    Returns
    -------
    Cloud
        float64 coordinates; colours in [0, 1]; every other column a field
        (integer-valued columns as int32).
    """
    data = read_bytes(path)
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\x00" in data[:65536]:
        raise fail(path, f"is binary, not a {fmt.upper()} text file; check the file or pass format=")
    header, start, sep, lineno, notes = _lead(path, data)
    body = data[start:]
    if sep == b";":
        if b"," in body.split(b"\n", 1)[0]:
            notes.append("semicolon-separated: commas read as decimal marks")
        body = body.replace(b",", b".").replace(b";", b" ")
    elif sep == b",":
        body = body.replace(b",", b" ")
    first_row = body.split(b"\n", 1)[0].split()
    ncols = len(first_row)
    if ncols < 3:
        raise fail(path, f"line {lineno} has {ncols} values; a point needs at least x, y, z")
    values = parse_floats(path, body, ncols=ncols, what="text", first_line=lineno)
    if header is not None:
        if len(header) != ncols:
            raise fail(
                path, f"header names {len(header)} columns but the rows hold {ncols} values; fix the header line"
            )
        parts = _named(values, header, notes)
    else:
        parts = _guessed(values, notes, pts=fmt == "pts")
    meta = {
        "text_separator": {None: "whitespace", b",": "comma", b";": "semicolon"}[sep],
        "text_header": header,
        "columns": parts["said"],
    }
    return make_cloud(
        parts["points"],  # type: ignore[arg-type]
        colors=parts.get("colors"),  # type: ignore[arg-type]
        normals=parts.get("normals"),  # type: ignore[arg-type]
        fields=parts["fields"],  # type: ignore[arg-type]
        path=path,
        fmt=fmt,
        notes=notes,
        meta=meta,
    )


def write_csv(cloud: Cloud, path: str | os.PathLike[str], *, labels: bool = True) -> None:
    """Write ``cloud`` as comma-separated text with a header line.

    Columns as in PLY: ``x,y,z`` (input coordinates, 17 significant digits),
    ``red,green,blue`` (0..255), ``nx,ny,nz``, the fields, then
    ``class,leaf_id,plant_id`` when ``labels``.
    """
    cols = cloud_columns(cloud, labels=labels)
    with atomic_write(path, "wb") as f:
        f.write((",".join(cols) + "\n").encode("utf-8"))
        write_table(f, cols, delimiter=",")
