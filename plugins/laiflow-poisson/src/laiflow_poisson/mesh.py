"""Leaf area from a surface mesh: screened Poisson trimmed to an open sheet, ball pivoting.

A leaf is an open sheet, not the boundary of a solid. Screened Poisson reconstruction
always returns a closed (watertight) surface, so untrimmed it wraps the leaf in a shell
of several times its area. :func:`poisson_sheet` cuts that shell back to the sampled
sheet with four tests on every triangle:

1. *density*: every vertex's Poisson density (how many input points supported it) is
   above the ``density_quantile`` of all vertex densities;
2. *distance*: the triangle's centroid is within ``max_distance`` of an input point
   (removes the far side of the shell);
3. *one side*: the triangle's normal agrees (cosine > ``min_normal_cos``) with the
   oriented normal of its nearest input point. A thick leaf (multi-view-stereo noise
   along the viewing rays) with consistently oriented normals gives one sheet through
   its middle; the closing shell around it faces the other way or sideways and goes;
4. *footprint*: the centroid lies inside the local hull of its nearest input points
   (no angular gap of 180 degrees or more, seen in the tangent plane), which cuts the
   rim that Poisson extrapolates past the leaf's outline.

The area is the sum of the kept triangles. Like any estimator bounded by the samples,
it falls short of the true outline by about the gap between the outermost samples and
the edge: with uniform random sampling that is about 0.9 point spacing times the
perimeter (-4 % on an 8 cm wide strip sampled at 1.7 mm); it shrinks with density.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from laiflow_poisson.normals import inside_footprint, orient_normals, pca_normals

__all__ = ["SheetMesh", "auto_depth", "ball_pivoting_sheet", "poisson_sheet", "triangle_areas"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SheetMesh:
    """A leaf's surface mesh and its area.

    Attributes
    ----------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int
        The kept triangles only.
    area_m2 : float
        Sum of the kept triangles' areas.
    untrimmed_area_m2 : float
        Area of the raw reconstruction (for Poisson: the closed shell).
    spacing_m : float
        Median nearest-neighbour distance of the input points.
    diagnostics : dict
        Depth, counts of triangles removed by each test, flags.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    area_m2: float
    untrimmed_area_m2: float
    spacing_m: float
    diagnostics: dict[str, Any] = field(default_factory=dict)


def triangle_areas(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Areas of triangles.

    Parameters
    ----------
    vertices : (V, 3) ndarray of float, metres
    triangles : (T, 3) ndarray of int

    Returns
    -------
    (T,) ndarray of float, m2
    """
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    return 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)


def _spacing(points: np.ndarray, tree: cKDTree) -> float:
    d, _ = tree.query(points, k=2, workers=-1)
    nz = d[:, 1][d[:, 1] > 0]
    return float(np.median(nz)) if len(nz) else 0.0


def auto_depth(points: np.ndarray, spacing: float, *, lo: int = 5, hi: int = 10) -> int:
    """Octree depth whose finest cell is about one point spacing.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    spacing : float
        Point spacing, metres.
    lo, hi : int
        Bounds of the returned depth.
    """
    extent = float(np.ptp(np.asarray(points, dtype=float), axis=0).max()) * 1.1
    if spacing <= 0 or extent <= 0:
        return lo
    return int(np.clip(np.ceil(np.log2(extent / spacing)), lo, hi))


def _empty(spacing: float, reason: str) -> SheetMesh:
    return SheetMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), 0.0, 0.0, spacing, {"flags": [reason]})


def _oriented(points: np.ndarray, tree: cKDTree, k: int, reference: np.ndarray | None) -> np.ndarray:
    nrm, idx = pca_normals(points, k=k, tree=tree)
    if reference is None:
        # The leaf's own least-variance direction: a fixed, data-derived side.
        c = points - points.mean(axis=0)
        reference = np.linalg.eigh(c.T @ c)[1][:, 0]
    return orient_normals(nrm, idx, reference=reference)


def _prepare(
    points: np.ndarray, k: int, reference: np.ndarray | None
) -> SheetMesh | tuple[np.ndarray, cKDTree, float, np.ndarray]:
    """Points, their tree, spacing and oriented normals, or an empty result when unusable."""
    pts = np.ascontiguousarray(points, dtype=float)
    if len(pts) < 10:
        return _empty(0.0, "too_few_points")
    tree = cKDTree(pts)
    spacing = _spacing(pts, tree)
    if spacing <= 0:
        return _empty(0.0, "degenerate_points")
    return pts, tree, spacing, _oriented(pts, tree, k, reference)


def _point_cloud(points: np.ndarray, normals: np.ndarray) -> Any:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.normals = o3d.utility.Vector3dVector(normals)
    return pcd


def poisson_sheet(
    points: np.ndarray,
    *,
    depth: int | None = None,
    density_quantile: float = 0.02,
    max_distance_spacing: float = 4.0,
    min_normal_cos: float = 0.5,
    normal_neighbours: int = 20,
    footprint_neighbours: int = 16,
    trim: bool = True,
    reference: np.ndarray | None = None,
) -> SheetMesh:
    """Screened Poisson surface of one leaf, trimmed to the open sheet.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        The leaf's points (not modified).
    depth : int, optional
        Poisson octree depth; default :func:`auto_depth` (finest cell ~ one spacing).
    density_quantile : float
        Vertices whose Poisson density is below this quantile are dropped.
    max_distance_spacing : float
        Triangles farther than this many point spacings from every input point are
        dropped.
    min_normal_cos : float
        Smallest cosine between a kept triangle's normal and its nearest point's
        oriented normal.
    normal_neighbours, footprint_neighbours : int
        Neighbourhood sizes of the normal estimation and of the footprint test.
    trim : bool
        False returns the raw closed reconstruction (to show why trimming matters).
    reference : (3,) ndarray of float, optional
        Side the normals should face (default: the leaf's least-variance direction).

    Returns
    -------
    SheetMesh
        ``area_m2`` is 0 with the flag ``too_few_points`` under 10 points.
    """
    import open3d as o3d

    prep = _prepare(points, normal_neighbours, reference)
    if isinstance(prep, SheetMesh):
        return prep
    pts, tree, spacing, nrm = prep
    d = auto_depth(pts, spacing) if depth is None else int(depth)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
            _point_cloud(pts, nrm), depth=d, linear_fit=False, n_threads=1
        )  # threads make it nondeterministic
    verts = np.asarray(mesh.vertices).copy()
    tris = np.asarray(mesh.triangles).astype(np.int64)
    areas = triangle_areas(verts, tris)
    full = float(areas.sum())
    diag: dict[str, Any] = {"depth": d, "n_triangles": len(tris), "flags": []}
    if not trim or len(tris) == 0:
        return SheetMesh(verts, tris, full, full, spacing, diag)
    dens = np.asarray(dens)
    keep = (dens >= np.quantile(dens, density_quantile))[tris].all(axis=1)
    diag["dropped_density"] = int((~keep).sum())
    centroid = verts[tris].mean(axis=1)
    dist, nearest = tree.query(centroid, workers=-1)
    near = dist <= max_distance_spacing * spacing
    diag["dropped_distance"] = int((keep & ~near).sum())
    keep &= near
    fn = np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    side = np.einsum("ij,ij->i", fn, nrm[nearest]) > min_normal_cos
    diag["dropped_side"] = int((keep & ~side).sum())
    keep &= side
    sel = np.flatnonzero(keep)
    inside = inside_footprint(centroid[sel], nrm[nearest[sel]], pts, k=footprint_neighbours, tree=tree)
    diag["dropped_footprint"] = int((~inside).sum())
    keep[sel[~inside]] = False
    area = float(areas[keep].sum())
    log.debug("poisson depth %d: %d of %d triangles kept, %.5g of %.5g m2", d, int(keep.sum()), len(tris), area, full)
    return SheetMesh(verts, tris[keep], area, full, spacing, diag)


def ball_pivoting_sheet(
    points: np.ndarray,
    *,
    radii_spacing: tuple[float, ...] = (2.0, 4.0, 8.0),
    normal_neighbours: int = 20,
    reference: np.ndarray | None = None,
) -> SheetMesh:
    """Ball-pivoting mesh through the leaf's points (Bernardini et al. 1999).

    It interpolates the points, so it needs no trimming, but it leaves holes where
    sampling is sparse (under-estimate) and on a thick, noisy leaf it zig-zags between
    both faces (over-estimate): see the package README for measured errors.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    radii_spacing : tuple of float
        Ball radii in multiples of the measured point spacing.
    normal_neighbours : int
        Neighbourhood size of the normal estimation.
    reference : (3,) ndarray of float, optional
        Side the normals should face.

    Returns
    -------
    SheetMesh
    """
    import open3d as o3d

    prep = _prepare(points, normal_neighbours, reference)
    if isinstance(prep, SheetMesh):
        return prep
    pts, _tree, spacing, nrm = prep
    radii = o3d.utility.DoubleVector([float(r) * spacing for r in radii_spacing])
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(_point_cloud(pts, nrm), radii)
    verts = np.asarray(mesh.vertices).copy()
    tris = np.asarray(mesh.triangles).astype(np.int64)
    area = float(triangle_areas(verts, tris).sum())
    return SheetMesh(verts, tris, area, area, spacing, {"n_triangles": len(tris), "flags": []})
