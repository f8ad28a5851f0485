"""Tests that tell a soil plane from other planes: the soil band, spatial extent and fill, surface alignment."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry.area.projected import plane_basis

__all__ = ["extent_and_fill", "local_normals", "soil_band", "surface_alignment"]

_STABLE = 0.95  # median |cos| between neighbouring local normals at which their scale is accepted


def soil_band(heights: np.ndarray, *, threshold: float) -> float:
    """Half-thickness of the soil slab around a plane: the threshold, widened for rough soil.

    2.5 robust standard deviations (1.4826 MAD) of the heights within 3
    thresholds of the plane, clipped to [threshold, 3 threshold]. Thin soil
    keeps the threshold; soil rougher than the threshold is judged (and
    labelled) as the slab it really fills, not as a surface with most of its
    points "beside" it. Both sides of the plane count, so the band means the
    same for any candidate plane, soil or not.

    Parameters
    ----------
    heights : (N,) ndarray of float
        Signed distances of the points to the plane, in the units of `threshold`.
    threshold : float
        Inlier distance to the plane.

    Returns
    -------
    float
        The half-thickness, in the units of `heights`.
    """
    near = heights[np.abs(heights) <= 3 * threshold]
    if near.size < 3:
        return threshold
    sigma = 1.4826 * float(np.median(np.abs(near - np.median(near))))
    return float(np.clip(2.5 * sigma, threshold, 3 * threshold))


def extent_and_fill(points: np.ndarray, inliers: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """How much of the cloud's footprint the inliers span, and how evenly they fill their own span.

    Both are measured on the plane, in the inliers' principal axes. extent:
    the inliers' 5-95 % range along their minor axis over the whole cloud's
    5-95 % range along that axis (a leaf, a stem or a strip is narrow).
    fill: share of the cells of the inliers' 2.5-97.5 % rectangle holding an
    inlier, with cells sized for ~8 inliers each if they were spread evenly
    and at least 64 cells (a set of scattered leaf tips, a line with strays,
    or a handful of points fills little).
    """
    uv = points @ plane_basis(normal).T
    uv_in = uv[inliers]
    c = uv_in - uv_in.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    ab = uv_in @ vecs  # column 0: minor axis, column 1: major axis
    span_in = np.subtract(*np.percentile(ab[:, 0], [95, 5]))
    span_all = np.subtract(*np.percentile(uv @ vecs[:, 0], [95, 5]))
    extent = float(span_in / span_all) if span_all > 0 else 0.0
    lo = np.percentile(ab, 2.5, axis=0)
    hi = np.percentile(ab, 97.5, axis=0)
    inside = ((ab >= lo) & (ab <= hi)).all(axis=1)
    area = float(np.prod(hi - lo))
    if not area > 0 or inside.sum() < 8:
        return extent, 0.0
    cell = math.sqrt(area / max(inside.sum() / 8.0, 64.0))
    shape = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64), 1)
    ij = np.minimum(((ab[inside] - lo) / cell).astype(np.int64), shape - 1)
    occupied = np.unique(ij[:, 0] * shape[1] + ij[:, 1]).size
    return extent, occupied / float(np.prod(shape))


def local_normals(surface: np.ndarray, tree: cKDTree, at: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (M, 3) of the `k`-nearest-neighbour patches of `surface` around `at` (M, 3),
    and the neighbours' rows (M, k)."""
    _, nbr = tree.query(at, k=k, workers=-1)
    nbr = nbr.reshape(len(at), k)
    q = surface[nbr]
    q = q - q.mean(axis=1, keepdims=True)
    return np.linalg.eigh(np.einsum("mki,mkj->mij", q, q))[1][:, :, 0], nbr


def surface_alignment(surface: np.ndarray, tree: cKDTree, at: np.ndarray, normal: np.ndarray) -> float:
    """Whether points lie on a surface *in* the plane (soil) or on surfaces crossing it (leaves).

    Median |cos| between `normal` and the local surface normals at `at`
    ((M, 3), the band's points). A local normal is the smallest principal
    axis of the k nearest of the distinct points `surface` (`tree` is built
    on them), at the smallest k in 16, 32, ..., 256 whose normals are stable
    (median |cos| >= 0.95 between a point's normal and that of its (k/2)-th
    neighbour): k = 16 on clean surfaces (a patch a few spacings wide,
    narrower than a leaf), more where noise is thicker than the spacing.
    """
    if len(at) == 0 or len(surface) < 4:
        return 0.0
    for k in (16, 32, 64, 128, 256):
        k = min(k, len(surface))
        v, nbr = local_normals(surface, tree, at, k)
        w, _ = local_normals(surface, tree, surface[nbr[:, k // 2]], k)
        if np.median(np.abs(np.einsum("ij,ij->i", v, w))) >= _STABLE or k == len(surface):
            break
    return float(np.median(np.abs(v @ normal)))
