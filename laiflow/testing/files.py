"""Hand-made files with known content for tests: PLY bytes, a plant as a mesh, a fake installed plugin.

:func:`make_dist` writes a module and a ``.dist-info`` advertising its stages: put its folder first on
``sys.path`` (``monkeypatch.syspath_prepend``) or on ``PYTHONPATH`` (for a subprocess), and the
``laiflow.stages`` entry points find the stages as those of an installed plugin.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["make_dist", "make_ply", "plant_mesh"]

_FOR_NUMPY = {"f8": "double", "f4": "float", "i4": "int", "u1": "uchar", "i2": "short", "u2": "ushort", "i1": "char",
              "u4": "uint"}  # fmt: skip


def make_ply(
    columns: dict[str, np.ndarray],
    encoding: str,
    *,
    faces: list[list[int]] | None = None,
    before: int = 0,
    face_element: str = "face",
) -> bytes:
    """Hand-made PLY bytes: vertex ``columns`` (name -> typed array), optional faces.

    ``before`` > 0 puts a ``camera`` element with that many rows and a list
    property ahead of the vertices. ``faces`` go into an element named
    ``face_element`` (a ``face`` element makes the file a mesh; another name,
    e.g. ``range_grid``, is a list element the point-cloud reader skips).
    """
    n = len(next(iter(columns.values())))
    order = {"ascii": "<", "binary_little_endian": "<", "binary_big_endian": ">"}[encoding]
    head = ["ply", f"format {encoding} 1.0", "comment test"]
    if before:
        head += [f"element camera {before}", "property float focal", "property list uchar int tags"]
    head += [f"element vertex {n}"] + [f"property {_FOR_NUMPY[v.dtype.str[1:]]} {k}" for k, v in columns.items()]
    if faces is not None:
        head += [
            f"element {face_element} {len(faces)}",
            "property list uchar int vertex_indices",
            "property uchar flag",
        ]
    head.append("end_header")
    out = [("\n".join(head) + "\n").encode()]
    cams = [(1.5, list(range(i % 3))) for i in range(before)]
    if encoding == "ascii":
        out += [f"{f} {len(t)} {' '.join(map(str, t))}\n".encode() for f, t in cams]
        for i in range(n):
            out.append((" ".join(repr(v[i].item()) for v in columns.values()) + "\n").encode())
        out += [f"{len(f)} {' '.join(map(str, f))} 7\n".encode() for f in faces or []]
        return b"".join(out)
    for focal, tags in cams:
        out += [np.array(focal, order + "f4").tobytes(), bytes([len(tags)]), np.array(tags, order + "i4").tobytes()]
    arr = np.empty(n, dtype=[(k, order + v.dtype.str[1:]) for k, v in columns.items()])
    for k, v in columns.items():
        arr[k] = v
    out.append(arr.tobytes())
    for face in faces or []:
        out += [bytes([len(face)]), np.array(face, order + "i4").tobytes(), bytes([7])]
    return b"".join(out)


def plant_mesh(seed: int = 0) -> tuple[Any, dict[str, Any]]:
    """A one-plant synthetic scene's exact surfaces (soil, stem, blades; metres) as a vertex-coloured mesh."""
    import trimesh

    from laiflow.synth import make_scene

    scene = make_scene(layout="row", n_plants=1, seed=seed, density=0.05, transform=False, soil_margin_m=0.05)
    s = scene.surfaces
    colours = np.zeros((len(s.vertices), 3))
    colours[s.triangles.ravel()] = np.repeat(s.color, 3, axis=0)  # parts share no vertices
    rgba = np.column_stack([np.round(colours * 255), np.full(len(colours), 255)]).astype(np.uint8)
    return trimesh.Trimesh(s.vertices, s.triangles, vertex_colors=rgba, process=False), scene.truth


def make_dist(root: Path, dist: str, module: str, source: str, entries: dict[str, str]) -> Path:
    """Write ``root/<module>.py`` and a .dist-info of ``dist`` advertising ``entries`` in laiflow.stages.

    ``entries`` maps stage names to ``module:Class``. Returns ``root``.
    """
    root.mkdir(parents=True, exist_ok=True)
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{dist.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    lines = "\n".join(f"{k} = {v}" for k, v in entries.items())
    (info / "entry_points.txt").write_text(f"[laiflow.stages]\n{lines}\n")
    return root
