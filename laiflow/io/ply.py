"""PLY reading (ascii, binary little/big endian) and writing (binary little endian).

The reader is a small vectorised parser: every element without list
properties is one numpy structured dtype read with :func:`numpy.frombuffer`;
elements with list properties are read or skipped in runs of rows with equal
list lengths. A file with a ``face`` element (``vertex_indices``) is a mesh: its
surface is sampled (:func:`laiflow.io.mesh.mesh_to_cloud`); otherwise only the
``vertex`` element is used.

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
from laiflow.io._common import (
    COLOUR_NAMES,
    XYZ_NAMES,
    colours_to_unit,
    columns_to_cloud,
    decode_header,
    fail,
    find_triple,
    parse_floats,
    read_bytes,
)
from laiflow.io._writers import cloud_columns
from laiflow.io.atomic import atomic_write
from laiflow.io.mesh import MeshPart, MeshSampling, TriangleMesh, fan_triangles, mesh_to_cloud, vertex_colour_fn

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


def _skip_binary(
    path: str | os.PathLike[str],
    el: _Element,
    data: bytes,
    offset: int,
    order: str,
    collect: int | None = None,
    out: list[np.ndarray] | None = None,
) -> int:
    """Offset just after element ``el`` that starts at ``offset`` (binary).

    With ``collect`` (the index of a list property), the values of that list are appended
    to ``out`` as (rows, length) arrays, one per run of rows of equal list lengths.
    """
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
        if collect is not None and out is not None:
            out.append(np.array(rows[f"v{collect}"][:run]).reshape(run, -1))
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


#: Names of the face element's list of vertex indices.
FACE_LISTS = ("vertex_indices", "vertex_index")


def _face_list(el: _Element) -> int | None:
    """Index of the vertex-index list property of a ``face`` element, or None."""
    for i, p in enumerate(el.props):
        if p.count_code is not None and p.name in FACE_LISTS:
            return i
    return None


def _read_binary_mesh(
    path: str | os.PathLike[str],
    data: bytes,
    elements: list[_Element],
    vi: int,
    fi: int,
    offset: int,
    order: str,
    notes: list[str],
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The vertex rows and the face lists (runs of equal length) of a binary PLY mesh."""
    arr = np.empty(0)
    chunks: list[np.ndarray] = []
    li = _face_list(elements[fi])
    for i, el in enumerate(elements):
        if i == vi:
            dtype = el.dtype(order)
            held = (len(data) - offset) // dtype.itemsize if dtype.itemsize else 0
            if held < el.count:
                raise fail(path, f"binary PLY declares {el.count} vertices but the file holds only {held} (truncated?)")
            arr = np.frombuffer(data, dtype, el.count, offset)
            offset += el.count * dtype.itemsize
        elif i == fi:
            offset = _skip_binary(path, el, data, offset, order, collect=li, out=chunks)
        elif i < max(vi, fi):
            offset = _skip_binary(path, el, data, offset, order)
        else:
            try:
                offset = _skip_binary(path, el, data, offset, order)
            except Exception:
                notes.append(f"PLY element '{el.name}' after the mesh is truncated or corrupt; the mesh is complete")
                return arr, chunks
    if len(data) > offset:
        notes.append(f"ignored {len(data) - offset} bytes after the last PLY element")
    return arr, chunks


def _read_ascii_faces(
    path: str | os.PathLike[str], data: bytes, elements: list[_Element], fi: int, offset: int
) -> list[np.ndarray]:
    """The face lists of an ascii PLY mesh, as (rows, length) arrays of equal-length runs."""
    el = elements[fi]
    skip = sum(e.count for e in elements[:fi])
    lines = data[offset:].split(b"\n", skip + el.count)
    block = lines[skip : skip + el.count]
    if len(block) < el.count or (el.count and not block[-1].strip()):
        held = sum(1 for b in block if b.strip())
        raise fail(path, f"ascii PLY declares {el.count} faces but the file holds only {held} (truncated?)")
    first = data[:offset].count(b"\n") + skip + 1
    li = _face_list(el)
    if len(el.props) == 1:  # fast path: the list alone, every face of one length
        try:
            flat = np.array(b" ".join(block).split()).astype(np.float64)
        except ValueError:
            flat = None
        if flat is not None and flat.size:
            k = int(flat[0])
            if k >= 0 and flat.size == el.count * (k + 1) and (flat[:: k + 1] == k).all():
                return [_integers(path, flat.reshape(el.count, k + 1)[:, 1:], first)]
    rows: dict[int, list[list[float]]] = {}
    order: list[int] = []
    for n, line in enumerate(block):
        tokens = line.split()
        pos, got = 0, None
        try:
            for j, p in enumerate(el.props):
                if p.count_code is None:
                    pos += 1
                    continue
                length = int(tokens[pos])
                if j == li:
                    got = [float(t) for t in tokens[pos + 1 : pos + 1 + length]]
                    if len(got) != length:
                        raise IndexError
                pos += 1 + length
        except (ValueError, IndexError):
            shown = line.decode("utf-8", "replace")[:60]
            raise fail(
                path, f"line {first + n}: PLY face row is not a valid face: {shown!r}; fix or remove it"
            ) from None
        k = len(got or [])
        if k not in rows:
            rows[k] = []
            order.append(k)
        rows[k].append(got or [])
    return [_integers(path, np.array(rows[k], dtype=np.float64).reshape(len(rows[k]), k), first) for k in order]


def _integers(path: str | os.PathLike[str], values: np.ndarray, first: int) -> np.ndarray:
    if not np.isfinite(values).all() or (values != np.round(values)).any():
        raise fail(path, f"ascii PLY faces (from line {first}) hold vertex indices that are not whole numbers")
    return values.astype(np.int64)


def _mesh_faces(path: str | os.PathLike[str], chunks: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """Triangles from the face lists (polygons fanned) and the number of polygons split."""
    tris: list[np.ndarray] = []
    n_polygons = seen = 0
    for c in chunks:
        k = c.shape[1]
        if k < 3 and len(c):
            raise fail(
                path,
                f"PLY face {seen} has {k} corner(s); laiflow samples faces of 3 or more corners: "
                "remove such faces (or export the vertices alone as a point cloud)",
            )
        tris.append(fan_triangles(c.astype(np.int64, copy=False)))
        n_polygons += len(c) if k > 3 else 0
        seen += len(c)
    return (np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)), n_polygons


def _mesh_cloud(
    path: str | os.PathLike[str],
    arr: np.ndarray,
    vertex: _Element,
    face: _Element,
    chunks: list[np.ndarray],
    *,
    encoding: str,
    notes: list[str],
    sampling: MeshSampling | None,
) -> Cloud:
    lower = {p.name.lower(): p.name for p in vertex.props}
    xyz = find_triple(lower, XYZ_NAMES)
    if xyz is None:
        raise fail(path, f"ply has no x, y, z columns (found: {', '.join(lower.values()) or 'none'})")
    with np.errstate(invalid="ignore"):
        vertices = np.column_stack([np.asarray(arr[k], dtype=np.float64) for k in xyz])
    used = set(xyz)
    rgb = find_triple(lower, COLOUR_NAMES)
    faces, n_polygons = _mesh_faces(path, chunks)
    parts = None
    if rgb is not None:
        colours = colours_to_unit(np.column_stack([np.asarray(arr[k]) for k in rgb]), name="ply", notes=notes)
        parts = [MeshPart(0, len(faces), "vertex", vertex_colour_fn(faces, colours.astype(np.float64)))]
        used.update(rgb)
    dropped = [p.name for p in vertex.props if p.name not in used and not (rgb and p.name.lower() in ("alpha", "a"))]
    if dropped:
        notes.append(f"vertex properties {', '.join(dropped)} are not carried to the points sampled on the mesh")
    face_extra = [p.name for p in face.props if p.name not in FACE_LISTS]
    if face_extra:
        what = "texture coordinates are" if "texcoord" in face_extra else f"face properties {', '.join(face_extra)} are"
        notes.append(f"PLY {what} not read; for colours export vertex colours (or read a textured OBJ/GLB)")
    coord_dtype = np.result_type(*(np.dtype(next(p.code for p in vertex.props if p.name == k)) for k in xyz)).name
    mesh = TriangleMesh(vertices, faces, parts or [], n_polygons=n_polygons)
    meta = {"ply_encoding": encoding, "coord_dtype": coord_dtype}
    return mesh_to_cloud(mesh, path=path, fmt="ply", sampling=sampling, notes=notes, meta=meta)


def read_ply(path: str | os.PathLike[str], *, sampling: MeshSampling | None = None) -> Cloud:
    """Read a PLY file (ascii or binary, any numeric property types).

    Parameters
    ----------
    path : str or path-like
    sampling : MeshSampling, optional
        How to sample the surface when the file is a mesh (a ``face`` element with
        ``vertex_indices``); see :func:`laiflow.io.mesh.mesh_to_cloud`.

    Returns
    -------
    Cloud
        A point cloud: ``red/green/blue`` become colours in [0, 1], ``nx/ny/nz`` normals,
        every other vertex property a field; other elements are skipped, with a note in
        ``meta["notes"]``. A mesh: points sampled on its faces (polygons split into
        triangles), colours interpolated from the vertex colours, ``meta["mesh"]`` set.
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
    fi = next(
        (i for i, el in enumerate(elements) if el.name == "face" and el.count and _face_list(el) is not None), None
    )
    notes = [
        f"PLY has {el.count} {el.name} elements: using its {vertex.count} vertices only"
        for i, el in enumerate(elements)
        if el.name != "vertex" and el.count and i != fi
    ]
    if fi is not None:
        if encoding == "ascii":
            arr = _read_ascii(path, data, elements, vi, offset, notes)
            chunks = _read_ascii_faces(path, data, elements, fi, offset)
        else:
            arr, chunks = _read_binary_mesh(path, data, elements, vi, fi, offset, _ENCODINGS[encoding], notes)
        notes = [n for n in notes if "after the vertices is truncated" not in n]
        return _mesh_cloud(path, arr, vertex, elements[fi], chunks, encoding=encoding, notes=notes, sampling=sampling)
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
