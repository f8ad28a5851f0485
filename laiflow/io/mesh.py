"""Triangle meshes as input: read OBJ, glTF and GLB, and sample any mesh's surface into a cloud.

laiflow measures point clouds. A mesh (a phone app's or a photogrammetry tool's export) is
turned into one by sampling its surface: points drawn uniformly by area, as many as the
mesh's own resolution asks for (:func:`mesh_point_count`), with the colours of the mesh
at each point (vertex colours interpolated, or the texture looked up). The sampled points
are what the flow labels and what ``segmented.ply`` holds; ``cloud.meta["mesh"]`` (and
``input.mesh`` of result.json) says how they were drawn.

OBJ, glTF and GLB are read with trimesh; PLY meshes with laiflow's own PLY reader
(:mod:`laiflow.io.ply`), which hands its vertices and faces to :func:`mesh_to_cloud`.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import describe, fail, make_cloud, read_bytes

__all__ = [
    "MAX_MESH_POINTS",
    "MeshSampling",
    "TriangleMesh",
    "fan_triangles",
    "mesh_point_count",
    "mesh_to_cloud",
    "read_glb",
    "read_gltf",
    "read_obj",
    "sample_surface",
    "surface_topology",
]

logger = logging.getLogger(__name__)

#: Largest number of points drawn on a mesh unless ``MeshSampling.points`` asks for more.
#: Chosen on run time and memory, not on accuracy: the paper flow takes about 30 s and
#: 1 GB on 5 M points on 2 cores (docs/performance.md).
MAX_MESH_POINTS = 5_000_000

#: Colours of the samples of one part of a mesh: (global face index (n,), barycentric (n, 3))
#: to (n, 3) float colours in [0, 1].
ColourFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class MeshSampling:
    """How a mesh's surface is sampled into points.

    Parameters
    ----------
    points : int, optional
        Exactly this many points (not capped).
    spacing : float, optional
        Input units: one point per ``spacing**2`` of surface. Exclusive with ``points``.
        With neither, the spacing is the mesh's median edge length.
    seed : int
        Seeds the draw: the same mesh, options and seed give the same points.
    max_points : int
        Cap on the count derived from a spacing (:data:`MAX_MESH_POINTS`).
    """

    points: int | None = None
    spacing: float | None = None
    seed: int = 0
    max_points: int = MAX_MESH_POINTS

    def __post_init__(self) -> None:
        from laiflow.errors import UsageError

        if self.points is not None and self.spacing is not None:
            raise UsageError("give either --mesh-points or --mesh-spacing, not both")
        if self.points is not None and (
            isinstance(self.points, bool) or int(self.points) != self.points or self.points < 1
        ):
            raise UsageError(f"--mesh-points must be a whole number >= 1, got {self.points!r}")
        if self.spacing is not None and not (math.isfinite(self.spacing) and self.spacing > 0):
            raise UsageError(f"--mesh-spacing must be a positive number of input units, got {self.spacing!r}")
        if self.max_points < 1:
            raise UsageError(f"max_points must be >= 1, got {self.max_points!r}")

    @property
    def is_default(self) -> bool:
        """Whether neither ``points`` nor ``spacing`` was given."""
        return self.points is None and self.spacing is None


@dataclass
class MeshPart:
    """Faces ``[first, first + count)`` of a :class:`TriangleMesh` and where their colours come from."""

    first: int
    count: int
    colours: str  # "vertex", "face", "texture" or "none"
    colour_fn: ColourFn | None = None


@dataclass
class TriangleMesh:
    """A triangle soup, in input units, with the colour source of each part.

    Attributes
    ----------
    vertices : (V, 3) ndarray of float64
    faces : (F, 3) ndarray of int64
        Vertex indices, counter-clockwise seen from the front (not checked).
    parts : list of MeshPart
        Consecutive face ranges covering all faces (one per mesh of a scene).
    n_polygons : int
        Faces of four or more corners in the file, split into triangles.
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: list[MeshPart] = field(default_factory=list)
    n_polygons: int = 0

    def __post_init__(self) -> None:
        if not self.parts:
            self.parts = [MeshPart(0, len(self.faces), "none")]


def vertex_colour_fn(faces: np.ndarray, colours: np.ndarray) -> ColourFn:
    """Barycentric interpolation of per-vertex ``colours`` ((V, 3) in [0, 1]) over ``faces`` (F, 3)."""

    def fn(face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        corner = colours[faces[face]]  # (n, 3 corners, 3 channels)
        return np.einsum("nc,nck->nk", bary, corner)

    return fn


def fan_triangles(polygons: np.ndarray) -> np.ndarray:
    """Split polygons of equal corner count into triangles fanning from their first corner.

    Parameters
    ----------
    polygons : (F, k) ndarray of int, k >= 3

    Returns
    -------
    (F * (k - 2), 3) ndarray of int64
        Triangles ``(c0, c_i, c_i+1)``, the ``k - 2`` of each polygon in a row. Exact for
        convex polygons; a non-convex one may get triangles outside it.
    """
    p = np.asarray(polygons, dtype=np.int64)
    k = p.shape[1]
    if k == 3:
        return p.reshape(-1, 3)
    i = np.arange(1, k - 1)
    tri = np.stack([np.repeat(p[:, :1], k - 2, axis=1), p[:, i], p[:, i + 1]], axis=-1)
    return tri.reshape(-1, 3)


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) areas of ``faces`` (F, 3) over ``vertices`` (V, 3), in input units squared."""
    v = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def median_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Median length of the triangles' edges longer than zero (each edge once per face), input units."""
    v = vertices[faces]
    lengths = np.linalg.norm(v - np.roll(v, -1, axis=1), axis=2).ravel()
    lengths = lengths[lengths > 0]
    return float(np.median(lengths)) if lengths.size else 0.0


def mesh_point_count(area: float, *, spacing: float) -> int:
    """Points to draw on a surface: one per ``spacing**2`` of it.

    Parameters
    ----------
    area : float
        Surface area, input units squared.
    spacing : float
        Input units.

    Returns
    -------
    int
        ``ceil(area / spacing**2)``, at least 1. Uniform random points at that density lie a
        median 0.47 ``spacing`` from their nearest neighbour (``sqrt(ln 2 / pi)``, a
        Poisson process); a regular triangle mesh of edge ``spacing`` has 1.15 vertices per
        ``spacing**2``, so a mesh sampled at its median edge length gets about as many
        points as it has vertices, spread evenly over its area.
    """
    return max(1, math.ceil(area / spacing**2))


def sample_surface(
    vertices: np.ndarray, faces: np.ndarray, *, n_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Draw points uniformly over the area of a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) ndarray of float
    faces : (F, 3) ndarray of int
        With a positive total area.
    n_points : int
    rng : numpy.random.Generator

    Returns
    -------
    face : (n_points,) ndarray of int64
        Triangle of each point, drawn with probability proportional to its area.
    bary : (n_points, 3) ndarray of float64
        Barycentric coordinates of each point in its triangle, uniform over it.

    References
    ----------
    Osada, Funkhouser, Chazelle & Dobkin (2002), Shape distributions, ACM TOG 21(4), Sec. 4.2:
    ``p = (1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b + sqrt(r1) r2 c``.
    """
    cdf = np.cumsum(triangle_areas(vertices, faces))
    face = np.searchsorted(cdf, rng.random(n_points) * cdf[-1], side="right")
    face = np.minimum(face, len(cdf) - 1).astype(np.int64)
    r1, r2 = rng.random(n_points), rng.random(n_points)
    s = np.sqrt(r1)
    bary = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    return face, bary


def surface_topology(vertices: np.ndarray, faces: np.ndarray) -> dict[str, Any]:
    """Connected components and closedness of a triangle mesh.

    Vertices at the same position are one vertex (exports split them along texture seams).

    Parameters
    ----------
    vertices : (V, 3) ndarray of float
    faces : (F, 3) ndarray of int

    Returns
    -------
    dict
        ``n_components`` (pieces connected through shared vertices), ``watertight`` (every
        edge shared by exactly two triangles), ``n_closed_components`` and
        ``closed_area_fraction`` (components without a boundary or non-manifold edge, and
        their share of the area), ``closed_thickness`` (input units: ``2 V / A`` over the
        closed components, the thickness of a thin closed shell of volume V and area A, e.g.
        a leaf meshed over both its faces; None when there are none or their triangles are
        not consistently oriented, so that the volume is unknown).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    used, local = np.unique(faces.ravel(), return_inverse=True)
    _, merged = np.unique(vertices[used], axis=0, return_inverse=True)
    tri = merged.reshape(-1)[local].reshape(faces.shape)
    nv = int(tri.max()) + 1
    a = tri.ravel()
    b = np.roll(tri, -1, axis=1).ravel()
    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(nv, nv))
    n_comp, comp = connected_components(graph, directed=False)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keys, inverse, counts = np.unique(lo * nv + hi, return_inverse=True, return_counts=True)
    bad_edge = counts[inverse] != 2  # per face corner edge: boundary or non-manifold
    open_comp = np.zeros(n_comp, dtype=bool)
    open_comp[comp[a[bad_edge]]] = True
    face_comp = comp[tri[:, 0]]
    closed_face = ~open_comp[face_comp]
    areas = triangle_areas(vertices, faces)
    total = float(areas.sum())
    closed_area = float(areas[closed_face].sum())
    thickness = None
    if closed_face.any():
        directed = np.unique(a[closed_face.repeat(3)] * nv + b[closed_face.repeat(3)])
        if len(directed) == 3 * int(closed_face.sum()):  # each edge once each way: consistent winding
            v = vertices[faces[closed_face]] - vertices[used].mean(axis=0)
            signed = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])) / 6.0
            volume = np.abs(np.bincount(face_comp[closed_face], weights=signed, minlength=n_comp)).sum()
            thickness = float(2.0 * volume / closed_area) if closed_area > 0 else None
    return {
        "n_components": int(n_comp),
        "watertight": bool(len(keys) and (counts == 2).all()),
        "n_closed_components": int(n_comp - open_comp.sum()),
        "closed_area_fraction": closed_area / total if total > 0 else 0.0,
        "closed_thickness": thickness,
    }


def _check_mesh(path: str | os.PathLike[str], mesh: TriangleMesh, fmt: str) -> np.ndarray:
    """Validate ``mesh``; return its triangle areas."""
    what = fmt.upper()
    v, f = mesh.vertices, mesh.faces
    if len(f) == 0:
        raise fail(path, f"{what} mesh has no faces; export the mesh with its faces (or the points as PLY)")
    if f.min() < 0 or f.max() >= len(v):
        bad = int(np.flatnonzero((f < 0) | (f >= len(v))).min() // 3)
        raise fail(
            path,
            f"{what} face {bad} refers to vertex {int(f[bad].max() if f[bad].max() >= len(v) else f[bad].min())} "
            f"but the mesh has {len(v)} vertices (0..{len(v) - 1}); the file is corrupt: re-export it",
        )
    finite = np.isfinite(v).all(axis=1)
    bad_faces = ~finite[f].all(axis=1)
    if bad_faces.any():
        n_bad_v = int((~finite[np.unique(f[bad_faces])]).sum())
        raise fail(
            path,
            f"{what} mesh: {n_bad_v} vertices used by {int(bad_faces.sum())} faces have NaN or Inf coordinates; "
            "the mesh is corrupt: re-export it, or remove those vertices and faces",
        )
    areas = triangle_areas(v, f)
    if not areas.sum() > 0:
        raise fail(
            path,
            f"{what} mesh's {len(f)} faces have zero total area (every triangle has collinear or repeated corners); "
            "export the real surface",
        )
    return areas


def mesh_to_cloud(
    mesh: TriangleMesh,
    *,
    path: str | os.PathLike[str],
    fmt: str,
    sampling: MeshSampling | None = None,
    notes: list[str] | None = None,
    meta: dict[str, Any] | None = None,
) -> Cloud:
    """Sample ``mesh``'s surface into a :class:`Cloud`.

    Parameters
    ----------
    mesh : TriangleMesh
        Input units.
    path, fmt : str
        For messages and ``meta``.
    sampling : MeshSampling, optional
        Point count or spacing and seed; by default one point per square of the median
        edge length, seed 0, capped at :data:`MAX_MESH_POINTS`.
    notes : list of str, optional
        Reader notes so far; the sampling's own are appended.
    meta : dict, optional
        Further reader facts.

    Returns
    -------
    Cloud
        The sampled points with colours (when every part of the mesh has them) and the
        unit normals of their triangles; ``meta["mesh"]`` holds the mesh's facts and how
        it was sampled (documented in docs/result-schema.md, ``input.mesh``).

    Raises
    ------
    InputError
        No faces, a face index out of range, NaN/Inf coordinates on a face, zero area.
    """
    sampling = sampling or MeshSampling()
    notes = list(notes or [])
    areas = _check_mesh(path, mesh, fmt)
    area = float(areas.sum())
    edge = median_edge_length(mesh.vertices, mesh.faces)
    capped_from = None
    if sampling.points is not None:
        n, spacing, source = int(sampling.points), math.sqrt(area / int(sampling.points)), "mesh_points"
    else:
        spacing = sampling.spacing if sampling.spacing is not None else edge
        source = "mesh_spacing" if sampling.spacing is not None else "median_edge_length"
        n = mesh_point_count(area, spacing=spacing)
        if n > sampling.max_points:
            capped_from, n = n, sampling.max_points
            notes.append(
                f"the mesh's surface ({area:.6g} units^2) at one point per {spacing:.3g} units squared asks for "
                f"{capped_from} points; sampled the cap of {n} (spacing {math.sqrt(area / n):.3g}); set --mesh-points "
                "or --mesh-spacing to choose"
            )
    rng = np.random.default_rng(np.random.SeedSequence([int(sampling.seed), 0x6D657368]))  # "mesh": its own stream
    face, bary = sample_surface(mesh.vertices, mesh.faces, n_points=n, rng=rng)
    tri = mesh.vertices[mesh.faces[face]]
    points = np.einsum("nc,nck->nk", bary, tri)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    colors, colour_kind = _sample_colours(mesh, face, bary, notes)
    topo = surface_topology(mesh.vertices, mesh.faces)
    if topo["n_closed_components"]:
        thick = topo["closed_thickness"]
        notes.append(
            f"the mesh is {'closed (watertight)' if topo['watertight'] else 'partly closed'}: "
            f"{100 * topo['closed_area_fraction']:.0f} % of its surface is in {topo['n_closed_components']} closed "
            f"shell(s){f' with a mean thickness of {thick:.3g} units' if thick is not None else ''}; a leaf meshed "
            "over both its faces is sampled on both, so its area may come out up to twice the one-sided leaf area"
        )
    if mesh.n_polygons:
        notes.append(
            f"{mesh.n_polygons} faces of 4 or more corners were split into triangles from their first corner; "
            "if they are not convex, triangulate the mesh in the tool that made it"
        )
    info = {
        "n_vertices": len(mesh.vertices),
        "n_faces": len(mesh.faces),
        "n_polygons_split": int(mesh.n_polygons),
        "n_parts": len(mesh.parts),
        "surface_area": area,
        "median_edge_length": edge,
        **topo,
        "colours": colour_kind,
        "sampling": {
            "rule": "uniform by area; one point per spacing^2 of surface unless n_points was given",
            "spacing": spacing,
            "spacing_source": source,
            "n_points": n,
            "capped_from": capped_from,
            "seed": int(sampling.seed),
        },
    }
    logger.info(
        "%s: sampled %d points on %d triangles (area %.6g units^2, spacing %.3g from %s, seed %d)",
        os.fspath(path), n, len(mesh.faces), area, spacing, source, sampling.seed,
    )  # fmt: skip
    full_meta = {"coord_dtype": "float64", **(meta or {}), "mesh": info}
    return make_cloud(points, colors=colors, normals=normals, path=path, fmt=fmt, notes=notes, meta=full_meta)


def _sample_colours(
    mesh: TriangleMesh, face: np.ndarray, bary: np.ndarray, notes: list[str]
) -> tuple[np.ndarray | None, str]:
    """Colours of the samples from each part's source; None when any sampled part has none."""
    kinds = {p.colours for p in mesh.parts if p.count}
    if kinds == {"none"}:
        return None, "none"
    if "none" in kinds:
        n_none = sum(1 for p in mesh.parts if p.count and p.colours == "none")
        notes.append(f"{n_none} of {len(mesh.parts)} meshes in the file have no colours: the points carry none")
        return None, "none"
    colors = np.empty((len(face), 3), dtype=np.float32)
    for p in mesh.parts:
        sel = np.flatnonzero((face >= p.first) & (face < p.first + p.count))
        if sel.size and p.colour_fn is not None:
            colors[sel] = np.clip(p.colour_fn(face[sel], bary[sel]), 0.0, 1.0)
    return colors, "+".join(sorted(kinds))


# --- OBJ, glTF, GLB through trimesh -------------------------------------------------------


class _Collect(logging.Handler):
    """Collects trimesh's warnings while a file loads, to report them as reader notes."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(" ".join(record.getMessage().split())[:200])


def _texture_fn(faces: np.ndarray, first: int, uv: np.ndarray, image: Any) -> ColourFn:
    import trimesh

    def fn(face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        at = np.einsum("nc,nck->nk", bary, uv[faces[face - first]])
        return trimesh.visual.color.uv_to_color(at, image)[:, :3] / 255.0

    return fn


def _part_colours(geom: Any, faces: np.ndarray, first: int) -> tuple[str, ColourFn | None]:
    """Colour source of one trimesh mesh: ``faces`` (its own vertex indices) are global faces from ``first``."""
    visual = geom.visual
    kind = getattr(visual, "kind", None)
    if kind == "vertex":
        colours = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        fn = vertex_colour_fn(faces, colours)
        return "vertex", lambda face, bary: fn(face - first, bary)
    if kind == "face":
        colours = np.asarray(visual.face_colors, dtype=np.float64)[:, :3] / 255.0
        return "face", lambda face, bary: colours[face - first]
    if kind == "texture" and getattr(visual, "uv", None) is not None:
        material = visual.material
        simple = material.to_simple() if hasattr(material, "to_simple") else material
        image = getattr(simple, "image", None)
        if image is not None and len(visual.uv) == len(geom.vertices):
            return "texture", _texture_fn(faces, first, np.asarray(visual.uv, dtype=np.float64), image)
    return "none", None


def _obj_face_check(path: str | os.PathLike[str]) -> int:
    """Refuse OBJ faces of fewer than 3 corners (trimesh drops them silently); count polygons."""
    data = read_bytes(path)
    bad = re.search(rb"^[ \t]*f[ \t]+(\S+)(?:[ \t]+\S+)?[ \t]*\r?$", data, re.M)
    if bad is not None:
        line = data.count(b"\n", 0, bad.start()) + 1
        corners = len(data[bad.start() : bad.end()].split()) - 1
        raise fail(
            path,
            f"line {line}: a face with {corners} corner(s); laiflow samples faces of 3 or more corners: "
            "remove or fix that line",
        )
    return len(re.findall(rb"^[ \t]*f(?:[ \t]+\S+){4,}", data, re.M))


def _load_scene(path: str | os.PathLike[str], fmt: str, notes: list[str]) -> Any:
    import trimesh

    log = logging.getLogger("trimesh")
    collect, propagate = _Collect(), log.propagate
    log.addHandler(collect)
    log.propagate = False
    try:
        return trimesh.load_scene(os.fspath(path), file_type=fmt, process=False)
    except IndexError:
        raise fail(
            path, f"a {fmt.upper()} face refers to a vertex that does not exist; the file is corrupt: re-export it"
        ) from None
    except FileNotFoundError as exc:
        missing = exc.filename or str(exc).strip() or "a file"
        raise fail(
            path,
            f"refers to {os.path.basename(os.fspath(missing))}, which is missing; keep the files it names "
            "(buffers, textures) beside it",
        ) from None
    finally:
        log.removeHandler(collect)
        log.propagate = propagate
        notes.extend(f"trimesh: {m}" for m in dict.fromkeys(collect.messages[:3]))


def _gltf_check(path: str | os.PathLike[str], notes: list[str]) -> None:
    """Refuse a .gltf that is not JSON or whose buffers are missing; note missing images."""
    import json

    try:
        doc = json.loads(read_bytes(path))
    except (UnicodeDecodeError, ValueError) as exc:
        raise fail(path, f"is not glTF: not valid JSON ({describe(exc)})") from None
    if not isinstance(doc, dict):
        raise fail(path, "is not glTF: its JSON is not an object")
    base = os.path.dirname(os.fspath(path))
    for kind in ("buffers", "images"):
        for item in doc.get(kind) or []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if not isinstance(uri, str) or uri.startswith("data:"):
                continue
            from urllib.parse import unquote

            if not os.path.isfile(os.path.join(base, unquote(uri))):
                if kind == "buffers":
                    raise fail(path, f"refers to {uri}, which is missing; keep the .gltf beside its .bin files")
                notes.append(f"texture {uri} is missing: its colours are not read")


def _read_trimesh(path: str | os.PathLike[str], fmt: str, sampling: MeshSampling | None) -> Cloud:
    n_polygons = _obj_face_check(path) if fmt == "obj" else 0
    notes: list[str] = []
    if fmt == "gltf":
        _gltf_check(path, notes)
    scene = _load_scene(path, fmt, notes)
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    parts: list[MeshPart] = []
    points: list[np.ndarray] = []
    point_colours: list[np.ndarray | None] = []
    skipped: list[str] = []
    nv = nf = 0
    for node in scene.graph.nodes_geometry:
        matrix, name = scene.graph[node]
        geom = scene.geometry[name]
        m = np.asarray(matrix, dtype=np.float64)
        v = np.asarray(geom.vertices, dtype=np.float64) @ m[:3, :3].T + m[:3, 3] if len(geom.vertices) else None
        f = getattr(geom, "faces", None)
        if v is not None and f is not None and len(f):
            own = np.asarray(f, dtype=np.int64)
            kind, fn = _part_colours(geom, own, nf)
            parts.append(MeshPart(nf, len(own), kind, fn))
            verts.append(v)
            faces.append(own + nv)
            nv, nf = nv + len(v), nf + len(own)
        elif v is not None and type(geom).__name__ in ("PointCloud", "Trimesh"):  # points, or a mesh without faces
            points.append(v)
            c = getattr(geom, "colors", None) if type(geom).__name__ == "PointCloud" else None
            ok = c is not None and len(c) == len(v)
            point_colours.append(np.asarray(c, dtype=np.float64)[:, :3] / 255.0 if ok else None)
        elif v is not None:
            skipped.append(type(geom).__name__)
    if skipped:
        notes.append(f"ignored {len(skipped)} parts that are neither triangles nor points ({', '.join(set(skipped))})")
    meta = {"coord_dtype": "float64" if fmt == "obj" else "float32"}  # glTF stores positions as float32
    if not faces:
        if not points:
            raise fail(path, f"{fmt.upper()} file holds no triangles and no points; export the mesh with its faces")
        pts = np.concatenate(points)
        cols = None
        if all(c is not None for c in point_colours):
            cols = np.concatenate([c for c in point_colours if c is not None])
        notes.append(f"{fmt.upper()} has no faces: read its {len(pts)} vertices as a point cloud")
        return make_cloud(pts, colors=cols, path=path, fmt=fmt, notes=notes, meta=meta)
    if points:
        notes.append(f"ignored {sum(len(p) for p in points)} points that are not on any face (point-cloud parts)")
    mesh = TriangleMesh(np.concatenate(verts), np.concatenate(faces), parts, n_polygons=n_polygons)
    return mesh_to_cloud(mesh, path=path, fmt=fmt, sampling=sampling, notes=notes, meta=meta)


def read_obj(path: str | os.PathLike[str], *, sampling: MeshSampling | None = None) -> Cloud:
    """Read a Wavefront OBJ mesh (with its MTL and textures when beside it) and sample its surface.

    Faces of four or more corners are split into triangles; an OBJ of vertices only is read
    as a point cloud (with a note). See :func:`mesh_to_cloud` for what is returned.
    """
    return _read_trimesh(path, "obj", sampling)


def read_gltf(path: str | os.PathLike[str], *, sampling: MeshSampling | None = None) -> Cloud:
    """Read a glTF 2.0 file (``.gltf`` with its buffers and textures beside it) and sample its surface.

    Every mesh of the scene is placed by its node's transform and the meshes are sampled
    together, by area. Coordinates are kept as stored (glTF's +y is up: pass ``--up y`` if
    the soil is not found). See :func:`mesh_to_cloud` for what is returned.
    """
    return _read_trimesh(path, "gltf", sampling)


def read_glb(path: str | os.PathLike[str], *, sampling: MeshSampling | None = None) -> Cloud:
    """Read a binary glTF 2.0 file (``.glb``) and sample its surface, as :func:`read_gltf`."""
    return _read_trimesh(path, "glb", sampling)
