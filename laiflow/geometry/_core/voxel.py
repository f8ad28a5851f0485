"""Voxel-grid downsampling and carrying labels back to every input row.

Large clouds (field plots of tens of millions of points) are processed on one
representative point per voxel; :func:`expand_labels` then gives every input
row the labels of its voxel's representative, so outputs still line up with the
input row for row.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from laiflow.cloud import Cloud
from laiflow.geometry._core.checks import as_points

__all__ = ["VoxelReduction", "count_voxels", "expand_labels", "voxel_downsample", "voxel_index"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class VoxelReduction:
    """One point per occupied voxel, and which voxel every input point fell in.

    Attributes
    ----------
    points : (M, 3) ndarray of float64, units of the input
        The representative point of each occupied voxel.
    inverse : (N,) ndarray of int64
        Voxel (row of ``points``) of every input point: ``points[inverse]`` has one
        row per input point.
    counts : (M,) ndarray of int64
        Number of input points in each voxel (``bincount(inverse)``).
    representative : (M,) ndarray of int64
        The input row closest to each voxel's centroid (the row whose colours,
        normals and fields the voxel takes).
    voxel_size : float
        Edge length of the cubic voxels, units of the input.
    """

    points: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray
    representative: np.ndarray
    voxel_size: float


def voxel_index(points: np.ndarray, *, voxel_size: float, origin: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Number the occupied voxels of a cubic grid and give each point its voxel.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    voxel_size : float
        Edge of the cubic voxels, units of `points`.
    origin : (3,) ndarray of float, optional
        A corner of the grid (default: the minimum of `points`).

    Returns
    -------
    inverse : (N,) ndarray of int64
        Voxel number of each point, ``0 .. M-1`` in lexicographic (i, j, k) order.
    n_voxels : int
        M, the number of occupied voxels.

    Raises
    ------
    ValueError
        If `voxel_size` is not a positive finite number or the points are not finite.
    """
    pts = as_points(points)
    if len(pts) == 0:
        _check_size(voxel_size)
        return np.zeros(0, dtype=np.int64), 0
    key = _voxel_keys(pts, voxel_size, origin)
    if key.ndim == 1:
        _, inverse = np.unique(key, return_inverse=True)
    else:  # an absurdly fine grid over a huge extent: unique rows instead of one integer key
        _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1).astype(np.int64)
    return inverse, int(inverse.max()) + 1


def count_voxels(points: np.ndarray, *, voxel_size: float, origin: np.ndarray | None = None) -> int:
    """The number of occupied voxels :func:`voxel_index` finds, without numbering them (one sort, no inverse).

    Examples
    --------
    >>> count_voxels(np.array([[0.0, 0, 0], [0.5, 0, 0], [1.5, 0, 0]]), voxel_size=1.0)
    2
    """
    pts = as_points(points)
    if len(pts) == 0:
        _check_size(voxel_size)
        return 0
    key = _voxel_keys(pts, voxel_size, origin)
    if key.ndim == 1:
        key.sort()
        return int(np.count_nonzero(np.diff(key))) + 1
    return len(np.unique(key, axis=0))


def _check_size(voxel_size: float) -> None:
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel_size must be a positive number, got {voxel_size!r}")


def _voxel_keys(pts: np.ndarray, voxel_size: float, origin: np.ndarray | None) -> np.ndarray:
    """One int64 key per point in lexicographic (i, j, k) order, or the (N, 3) indices when that would overflow."""
    _check_size(voxel_size)
    lo = pts.min(axis=0) if origin is None else np.asarray(origin, dtype=np.float64).reshape(3)
    ijk = np.floor((pts - lo) / voxel_size).astype(np.int64)
    ijk -= ijk.min(axis=0)
    dims = ijk.max(axis=0) + 1
    if float(np.prod(dims.astype(np.float64))) < 2.0**62:
        return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    return ijk


def voxel_downsample(
    points: np.ndarray,
    *,
    voxel_size: float,
    representative: Literal["centroid", "nearest"] = "centroid",
    origin: np.ndarray | None = None,
) -> VoxelReduction:
    """Reduce a cloud to one point per occupied voxel.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    voxel_size : float
        Edge of the cubic voxels, units of `points`.
    representative : {"centroid", "nearest"}
        ``"centroid"``: the mean of the voxel's points (smooths noise);
        ``"nearest"``: the input point closest to that mean (keeps input points).
    origin : (3,) ndarray of float, optional
        A corner of the grid (default: the minimum of `points`).

    Returns
    -------
    VoxelReduction
        ``points`` (M, 3), ``inverse`` (N,), ``counts`` (M,), ``representative`` (M,).

    Notes
    -----
    Every input point is within ``sqrt(3) * voxel_size`` of its voxel's
    representative. The reduction is deterministic: voxels are numbered in
    lexicographic grid order, ties between equally near points go to the lower row.

    Examples
    --------
    A 10 x 10 grid of 1 cm steps on 2 cm voxels: four points a voxel.

    >>> x, y = np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01)
    >>> red = voxel_downsample(np.c_[x.ravel(), y.ravel(), np.zeros(100)], voxel_size=0.02)
    >>> len(red.points), red.counts.tolist() == [4] * 25, np.round(red.points[0], 3).tolist()
    (25, True, [0.005, 0.005, 0.0])
    """
    if representative not in ("centroid", "nearest"):
        raise ValueError(f"representative must be 'centroid' or 'nearest', got {representative!r}")
    pts = as_points(points)
    inverse, m = voxel_index(pts, voxel_size=voxel_size, origin=origin)
    counts = np.bincount(inverse, minlength=m).astype(np.int64)
    centroid = np.empty((m, 3))
    for axis in range(3):
        centroid[:, axis] = np.bincount(inverse, weights=pts[:, axis], minlength=m) / np.maximum(counts, 1)
    d2 = ((pts - centroid[inverse]) ** 2).sum(axis=1)
    rep = _nearest_per_voxel(inverse, d2, counts)
    out = centroid if representative == "centroid" else pts[rep].copy()
    logger.debug("voxel size %g: %d points -> %d voxels", voxel_size, len(pts), m)
    return VoxelReduction(out, inverse, counts, rep, float(voxel_size))


def _nearest_per_voxel(inverse: np.ndarray, d2: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Each voxel's row of least ``d2``, ties to the lower row: one stable sort by voxel, no 3-key lexsort.

    (A lexsort by voxel, ``d2`` and row gives the same rows at several times the cost on millions of points.)
    """
    if len(counts) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(inverse, kind="stable")  # rows ascending within a voxel
    d2s = d2[order]
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    least = np.flatnonzero(d2s == np.repeat(np.minimum.reduceat(d2s, starts), counts))
    group = inverse[order[least]]
    first = least[np.concatenate(([True], np.diff(group) != 0))]  # the first (lowest row) of each voxel's least
    return order[first].astype(np.int64)


def expand_labels(full_cloud: Cloud, reduced_cloud: Cloud, inverse: np.ndarray) -> Cloud:
    """Give every row of the full cloud the labels of its voxel in the reduced cloud.

    Parameters
    ----------
    full_cloud : Cloud
        The cloud before downsampling (N points). Not modified.
    reduced_cloud : Cloud
        The labelled downsampled cloud (M points).
    inverse : (N,) ndarray of int
        Row of `reduced_cloud` for every row of `full_cloud` (``VoxelReduction.inverse``).

    Returns
    -------
    Cloud
        A new cloud sharing `full_cloud`'s coordinates, colours and fields, with
        ``cls``, ``leaf_id`` and ``plant_id`` taken from `reduced_cloud` row
        ``inverse[i]`` for every input row ``i``.

    Raises
    ------
    ValueError
        If `inverse` does not have one entry per full row or points past the reduced cloud.
    """
    inv = np.asarray(inverse)
    n, m = len(full_cloud), len(reduced_cloud)
    if inv.shape != (n,) or not np.issubdtype(inv.dtype, np.integer):
        raise ValueError(f"inverse must be ({n},) integers (one voxel per full row), got {inv.dtype} {inv.shape}")
    if n and (inv.min() < 0 or inv.max() >= m):
        raise ValueError(f"inverse refers to rows outside the reduced cloud of {m} points")
    out = dataclasses.replace(full_cloud, meta=dict(full_cloud.meta), fields=dict(full_cloud.fields))
    out.cls = reduced_cloud.cls[inv].copy()
    out.leaf_id = reduced_cloud.leaf_id[inv].copy()
    out.plant_id = reduced_cloud.plant_id[inv].copy()
    return out
