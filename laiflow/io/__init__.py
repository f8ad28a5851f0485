"""Point-cloud files in and out: :func:`read` any supported format into a
:class:`~laiflow.cloud.Cloud`, :func:`write` a (labelled) cloud.

Readers: PLY, PCD, XYZ/TXT/CSV/PTS, LAS/LAZ, NPY/NPZ, E57 (optional extra), and
meshes (OBJ, glTF/GLB, PLY with faces), whose surface is sampled into points
(:mod:`laiflow.io.mesh`). Every problem with an input file is an :class:`~laiflow.errors.InputError`
whose one-line message names the file and says what is wrong.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping
from pathlib import Path

from laiflow.cloud import Cloud
from laiflow.errors import LaiflowError, UsageError
from laiflow.io._common import check_file, describe, fail
from laiflow.io.arrays import read_npy, read_npz, write_npz
from laiflow.io.atomic import atomic_write, atomic_write_json, atomic_write_text
from laiflow.io.e57 import read_e57
from laiflow.io.las import iter_las_chunks, read_las
from laiflow.io.mesh import MeshSampling, read_glb, read_gltf, read_obj
from laiflow.io.pcd import read_pcd, write_pcd
from laiflow.io.ply import read_ply, write_ply
from laiflow.io.text import read_text, write_csv

__all__ = [
    "MESH_FORMATS",
    "READ_FORMATS",
    "WRITE_FORMATS",
    "MeshSampling",
    "atomic_write",
    "atomic_write_json",
    "atomic_write_text",
    "iter_las_chunks",
    "read",
    "write",
    "write_segmented_ply",
]

logger = logging.getLogger(__name__)


def _text(fmt: str) -> Callable[[str | os.PathLike[str]], Cloud]:
    return lambda path: read_text(path, fmt=fmt)


#: Format name (also the file extension) to reader.
READ_FORMATS: dict[str, Callable[[str | os.PathLike[str]], Cloud]] = {
    "ply": read_ply,
    "pcd": read_pcd,
    "xyz": _text("xyz"),
    "txt": _text("txt"),
    "csv": _text("csv"),
    "pts": _text("pts"),
    "las": read_las,
    "laz": read_las,
    "npy": read_npy,
    "npz": read_npz,
    "e57": read_e57,
    "obj": read_obj,
    "glb": read_glb,
    "gltf": read_gltf,
}

#: Formats that may hold a mesh; their readers take ``sampling=`` (:class:`MeshSampling`).
MESH_FORMATS = frozenset({"ply", "obj", "glb", "gltf"})

#: Format name to writer ``(cloud, path, *, labels)``.
WRITE_FORMATS: dict[str, Callable[..., None]] = {
    "ply": write_ply,
    "pcd": write_pcd,
    "csv": write_csv,
    "npz": write_npz,
}


def _format(path: str | os.PathLike[str], fmt: str | None, known: Mapping[str, object], what: str) -> str:
    if fmt is not None:
        key = fmt.lower().lstrip(".")
        if key not in known:
            raise UsageError(f"unknown {what} format {fmt!r}; use one of: {', '.join(known)}")
        return key
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in known:
        shown = f"extension '.{ext}'" if ext else "no extension"
        raise fail(path, f"{shown} is not a point-cloud format laiflow {what}s ({', '.join(known)}); pass format=")
    return ext


def read(path: str | os.PathLike[str], *, format: str | None = None, mesh: MeshSampling | None = None) -> Cloud:
    """Read a point-cloud file, or sample a mesh file's surface.

    Parameters
    ----------
    path : str or path-like
    format : str, optional
        One of :data:`READ_FORMATS`; by default from the extension
        (case-insensitive).
    mesh : MeshSampling, optional
        Point count or spacing and seed for meshes (OBJ, glTF/GLB, PLY with faces);
        by default one point per square of the mesh's median edge length, seed 0.
        Ignored, with a note, for point clouds.

    Returns
    -------
    Cloud
        Rows with NaN/Inf coordinates dropped (``meta["n_dropped_nonfinite"]``),
        large coordinates recentred (``cloud.offset``), ``meta["format"]``
        and ``meta["notes"]`` (things the user should know) set; for a mesh
        ``meta["mesh"]`` (its facts and how it was sampled).

    Raises
    ------
    InputError
        The file is missing, a directory, empty, corrupt, truncated, holds
        no points, is of an unknown format, or is a degenerate mesh.
    """
    fmt = _format(path, format, READ_FORMATS, "read")
    check_file(path)
    try:
        if fmt in MESH_FORMATS and mesh is not None:
            cloud = READ_FORMATS[fmt](path, sampling=mesh)  # type: ignore[call-arg]
        else:
            cloud = READ_FORMATS[fmt](path)
    except LaiflowError:
        raise
    except MemoryError:
        raise fail(path, "does not fit in memory; for LAS/LAZ use iter_las_chunks") from None
    except Exception as exc:  # a reader missed a damaged-file case: still one clear line
        logger.debug("reader for %s failed unexpectedly", fmt, exc_info=True)
        raise fail(path, f"cannot be read as {fmt.upper()} ({describe(exc)}); the file may be corrupt") from exc
    if mesh is not None and not mesh.is_default and cloud.meta.get("mesh") is None:
        cloud.meta["notes"].append("--mesh-points / --mesh-spacing ignored: the input is a point cloud, not a mesh")
    said = cloud.meta.get("columns")  # which columns were read as what, in the same line (once: not if a note says it)
    said = None if said in cloud.meta["notes"] else said
    logger.info("read %s: %d points (%s)%s", os.fspath(path), len(cloud), fmt, f"; {said}" if said else "")
    return cloud


def write(cloud: Cloud, path: str | os.PathLike[str], *, format: str | None = None, labels: bool = True) -> None:
    """Write ``cloud`` atomically.

    Parameters
    ----------
    cloud : Cloud
    path : str or path-like
    format : str, optional
        ``"ply"`` (binary little endian), ``"pcd"`` (binary), ``"csv"`` or
        ``"npz"``; by default from the extension.
    labels : bool
        Also write ``class``, ``leaf_id`` and ``plant_id`` per point.

    Notes
    -----
    Coordinates are written in input units and frame (``cloud.input_points``).
    JSON is for results (:func:`atomic_write_json`), not clouds.
    """
    ext = (format or Path(path).suffix).lower().lstrip(".")
    if ext == "json":
        raise UsageError(
            f"{os.fspath(path)}: JSON is not a point-cloud format; write clouds as .ply, .pcd, .csv or .npz"
        )
    if format is None and ext not in WRITE_FORMATS:
        raise UsageError(
            f"{os.fspath(path)}: cannot write '.{ext}' files; use .ply, .pcd, .csv or .npz (or pass format=)"
        )
    fmt = _format(path, format, WRITE_FORMATS, "write")
    WRITE_FORMATS[fmt](cloud, path, labels=labels)
    logger.info("wrote %s: %d points (%s)", os.fspath(path), len(cloud), fmt)


def write_segmented_ply(cloud: Cloud, path: str | os.PathLike[str]) -> None:
    """Write ``cloud`` as binary PLY with its labels (``class``, ``leaf_id``, ``plant_id``)."""
    write_ply(cloud, path, labels=True)
