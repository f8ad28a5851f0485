"""PLY reading (ascii, binary little/big endian) and writing (binary little endian).

The reader is a small vectorised parser: every element without list
properties is one numpy structured dtype read with :func:`numpy.frombuffer`;
elements with list properties (faces) are skipped in runs of rows with equal
list lengths. Only the ``vertex`` element is used.

Against plyfile (``benchmarks/library_choices.py``): on binary files its
memory-mapped read is the same numpy structured read; ascii files took it 3.6-4.2x
as long, and binary ones it does not memory-map (``mmap=False``) 160-240x.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import columns_to_cloud, decode_header, fail, parse_floats, read_bytes
from laiflow.io._writers import cloud_columns
from laiflow.io.atomic import atomic_write

__all__ = ["read_ply", "write_ply"]

logger = logging.getLogger(__name__)

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_NUMPY_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
                 "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip
_ENCODINGS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass
class _Property:
    name: str
    code: str  # numpy type code without byte order, e.g. "f4"
    count_code: str | None = None  # list properties: type of the length prefix


@dataclass
class _Element:
    name: str
    count: int
    props: list[_Property] = field(default_factory=list)

    @property
    def has_list(self) -> bool:
        return any(p.count_code for p in self.props)

    def dtype(self, order: str) -> np.dtype:
        return np.dtype([(p.name, order + p.code) for p in self.props])


def _header(path: str | os.PathLike[str], data: bytes) -> tuple[str, list[_Element], int]:
    """Parse the header: (encoding, elements, offset of the body)."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise fail(path, "not a PLY file (it must start with the line 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise fail(path, "PLY header has no 'end_header' line (truncated or corrupt header)")
    body = end + len(b"end_header")
    body += 2 if data.startswith(b"\r\n", body) else 1 if data.startswith(b"\n", body) else 0
    text = decode_header(path, data[:end], "PLY")
    encoding = None
    elements: list[_Element] = []
    for lineno, line in enumerate(text.splitlines()[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in _ENCODINGS:
                raise fail(
                    path,
                    f"PLY header line {lineno}: unknown format {line.strip()!r} "
                    "(expected ascii, binary_little_endian or binary_big_endian)",
                )
            encoding = words[1]
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise fail(
                    path,
                    f"PLY header line {lineno}: bad element line {line.strip()!r} (expected 'element <name> <count>')",
                )
            elements.append(_Element(words[1], int(words[2])))
        elif key == "property":
            if not elements:
                raise fail(path, f"PLY header line {lineno}: property before any element")
            elements[-1].props.append(_property(path, words, lineno))
        else:
            raise fail(path, f"PLY header line {lineno}: unexpected {line.strip()[:40]!r}; the header is corrupt")
    if encoding is None:
        raise fail(path, "PLY header has no 'format' line")
    for el in elements:
        names = [p.name for p in el.props]
        if len(set(names)) != len(names):
            raise fail(path, f"PLY element '{el.name}' declares a property twice ({', '.join(names)})")
    return encoding, elements, body


def _property(path: str | os.PathLike[str], words: list[str], lineno: int) -> _Property:
    def code(t: str) -> str:
        if t not in PLY_TYPES:
            raise fail(path, f"PLY header line {lineno}: unknown property type {t!r} (known: {', '.join(PLY_TYPES)})")
        return PLY_TYPES[t]

    if len(words) == 5 and words[1] == "list":
        count_code = code(words[2])
        if count_code[0] == "f":
            raise fail(path, f"PLY header line {lineno}: list length type must be an integer, got {words[2]!r}")
        return _Property(words[4], code(words[3]), count_code)
    if len(words) != 3:
        raise fail(path, f"PLY header line {lineno}: bad property line {' '.join(words)!r}")
    return _Property(words[2], code(words[1]))


def _skip_binary(path: str | os.PathLike[str], el: _Element, data: bytes, offset: int, order: str) -> int:
    """Offset just after element ``el`` that starts at ``offset`` (binary)."""
    if not el.has_list:
        need = el.count * el.dtype(order).itemsize
        if offset + need > len(data):
            raise fail(path, f"binary PLY element '{el.name}' is truncated ({el.count} declared)")
        return offset + need
    remaining, window = el.count, 1024
    while remaining:
        # Row dtype from the list lengths of the row at ``offset``; consume
        # the run of following rows that have the same lengths.
        parts: list[tuple[Any, ...]] = []
        lengths: list[tuple[str, int]] = []
        pos = offset
        for i, p in enumerate(el.props):
            if p.count_code is None:
                parts.append((f"v{i}", order + p.code))
                pos += int(p.code[1])
                continue
            width = int(p.count_code[1])
            if pos + width > len(data):
                raise fail(path, f"binary PLY element '{el.name}' is truncated ({el.count} declared)")
            n = int(np.frombuffer(data, order + p.count_code, 1, pos)[0])
            if n < 0:
                raise fail(path, f"binary PLY element '{el.name}' has a negative list length; the file is corrupt")
            parts += [(f"n{i}", order + p.count_code), (f"v{i}", order + p.code, (n,))]
            lengths.append((f"n{i}", n))
            pos += width + n * int(p.code[1])
        row = np.dtype(parts)
        take = min(remaining, window, (len(data) - offset) // row.itemsize)
        if take <= 0:
            raise fail(path, f"binary PLY element '{el.name}' is truncated ({el.count} declared)")
        rows = np.frombuffer(data, row, take, offset)
        same = np.ones(take, dtype=bool)
        for name, n in lengths:
            same &= rows[name] == n
        run = take if same.all() else int(np.argmin(same))
        offset += run * row.itemsize
        remaining -= run
        window = window * 2 if run == take else 1024
    return offset


def _read_binary(
    path: str | os.PathLike[str],
    data: bytes,
    elements: list[_Element],
    vi: int,
    offset: int,
    order: str,
    notes: list[str],
) -> np.ndarray:
    for el in elements[:vi]:
        offset = _skip_binary(path, el, data, offset, order)
    vertex = elements[vi]
    dtype = vertex.dtype(order)
    held = (len(data) - offset) // dtype.itemsize if dtype.itemsize else 0
    if held < vertex.count:
        raise fail(path, f"binary PLY declares {vertex.count} vertices but the file holds only {held} (truncated?)")
    arr = np.frombuffer(data, dtype, vertex.count, offset)
    offset += vertex.count * dtype.itemsize
    try:
        for el in elements[vi + 1 :]:
            offset = _skip_binary(path, el, data, offset, order)
    except Exception:
        notes.append("PLY data after the vertices is truncated or corrupt; the vertices are complete and used")
        return arr
    extra = len(data) - offset
    if extra >= dtype.itemsize and all(el.count == 0 for el in elements[vi + 1 :]):
        raise fail(
            path,
            f"binary PLY declares {vertex.count} vertices but holds {extra} bytes more "
            f"(room for {extra // dtype.itemsize} more vertices); fix the vertex count in the header",
        )
    if extra:
        notes.append(f"ignored {extra} bytes after the last PLY element")
    return arr


def _read_ascii(
    path: str | os.PathLike[str], data: bytes, elements: list[_Element], vi: int, offset: int, notes: list[str]
) -> np.ndarray:
    vertex = elements[vi]
    skip = sum(el.count for el in elements[:vi])
    parts = data[offset:].split(b"\n", skip + vertex.count)
    block = parts[skip : skip + vertex.count]
    if len(block) < vertex.count or (vertex.count and not block[-1].strip()):
        held = sum(1 for b in block if b.strip())
        raise fail(path, f"ascii PLY declares {vertex.count} vertices but the file holds only {held} (truncated?)")
    first = data[:offset].count(b"\n") + skip + 1
    values = parse_floats(
        path, b"\n".join(block), ncols=len(vertex.props), nrows=vertex.count, what="PLY vertex", first_line=first
    )
    rest = parts[skip + vertex.count] if len(parts) > skip + vertex.count else b""
    later = sum(el.count for el in elements[vi + 1 :])
    rows_left = len(rest.strip().splitlines()) if rest.strip() else 0
    if rows_left > later:
        raise fail(
            path,
            f"ascii PLY declares {vertex.count} vertices (and {later} later rows) but holds {rows_left} more rows; "
            "fix the counts in the header",
        )
    if rows_left < later:
        notes.append("PLY data after the vertices is truncated; the vertices are complete and used")
    arr = np.empty(vertex.count, dtype=vertex.dtype("="))
    for j, p in enumerate(vertex.props):
        col = values[:, j]
        if p.code[0] in "iu" and np.isfinite(col).all():
            info = np.iinfo(p.code)
            if (col != np.round(col)).any() or col.min(initial=0) < info.min or col.max(initial=0) > info.max:
                raise fail(
                    path,
                    f"ascii PLY property '{p.name}' is declared {p.code} but holds non-integer or out-of-range values",
                )
        arr[p.name] = col
    return arr


def read_ply(path: str | os.PathLike[str]) -> Cloud:
    """Read a PLY file (ascii or binary, any numeric property types).

    Returns
    -------
    Cloud
        ``red/green/blue`` become colours in [0, 1], ``nx/ny/nz`` normals,
        every other vertex property a field. Other elements (faces, edges)
        are skipped, with a note in ``meta["notes"]``.
    """
    data = read_bytes(path)
    encoding, elements, offset = _header(path, data)
    names = [el.name for el in elements]
    if "vertex" not in names:
        raise fail(path, f"PLY has no 'vertex' element (elements: {', '.join(names) or 'none'})")
    vi = names.index("vertex")
    vertex = elements[vi]
    if vertex.has_list:
        raise fail(path, "PLY vertex element has list properties; laiflow reads scalar vertex properties only")
    if vertex.count == 0:
        raise fail(path, "PLY declares 0 vertices; the file holds no points")
    notes = [
        f"PLY has {el.count} {el.name} elements: using its {vertex.count} vertices only"
        for el in elements
        if el.name != "vertex" and el.count
    ]
    if encoding == "ascii":
        arr = _read_ascii(path, data, elements, vi, offset, notes)
    else:
        arr = _read_binary(path, data, elements, vi, offset, _ENCODINGS[encoding], notes)
    columns = {p.name: arr[p.name].astype(np.dtype(p.code)) for p in vertex.props}
    return columns_to_cloud(columns, path=path, fmt="ply", notes=notes, meta={"ply_encoding": encoding})


def write_ply(cloud: Cloud, path: str | os.PathLike[str], *, labels: bool = True) -> None:
    """Write ``cloud`` as binary little-endian PLY.

    x, y, z are doubles in input coordinates (``cloud.input_points``);
    colours uchar ``red/green/blue``; normals float ``nx/ny/nz``; then the
    cloud's fields; with ``labels`` also uchar ``class``, int ``leaf_id``
    and int ``plant_id``.
    """
    columns = cloud_columns(cloud, labels=labels)
    dtype = np.dtype([(name, "<" + col.dtype.str[1:]) for name, col in columns.items()])
    arr = np.empty(len(cloud), dtype=dtype)
    for name, col in columns.items():
        arr[name] = col
    lines = ["ply", "format binary_little_endian 1.0", "comment written by laiflow",
             f"element vertex {len(cloud)}"]  # fmt: skip
    lines += [f"property {_NUMPY_TO_PLY[col.dtype.str[1:]]} {name}" for name, col in columns.items()]
    lines.append("end_header")
    with atomic_write(path, "wb") as f:
        f.write(("\n".join(lines) + "\n").encode("ascii"))
        f.write(arr.tobytes())
