"""One streaming pass over a whole cloud's rows, in place (compiled by numba).

The late per-plant stage (``traits.plant``) needs two small things from a cloud
of millions of points: the heights of each plant's points, grouped by plant,
and the soil points near the stem feet. Gathering the rows with numpy first
(``points[rows]``, then ``* scale``, then ``@ normal``, then a sort by plant)
makes four or five ``(N, 3)`` or ``(N,)`` temporaries, which is where the stage's
time went (``docs/method.md``, Traits). Here each row is read once and only what
is kept is written: the per-plant heights (a counting sort by plant id) and the
soil near the feet (the cells of a grid marked around them).

The arithmetic is numpy's, in the same order: a height is
``(x * n0 + y * n1 + z * n2 + offset) * scale`` and a soil point's plan
coordinates are ``(p * scale) @ basis.T``.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["grouped_heights", "soil_in_marked_cells"]


@numba.njit(cache=True, nogil=True)
def _grouped_heights(points, cls, group, c1, c2, normal, offset, scale, n_groups):  # pragma: no cover - compiled
    n = points.shape[0]
    starts = np.zeros(n_groups + 1, np.int64)
    for i in range(n):
        g = group[i]
        if g >= 0 and (cls[i] == c1 or cls[i] == c2):
            starts[g + 1] += 1
    for g in range(n_groups):
        starts[g + 1] += starts[g]
    fill = starts[:-1].copy()
    h = np.empty(starts[n_groups], np.float64)
    n0, n1, n2 = normal[0], normal[1], normal[2]
    for i in range(n):
        g = group[i]
        if g >= 0 and (cls[i] == c1 or cls[i] == c2):
            h[fill[g]] = (points[i, 0] * n0 + points[i, 1] * n1 + points[i, 2] * n2 + offset) * scale
            fill[g] += 1
    return h, starts


def grouped_heights(
    points: np.ndarray,
    cls: np.ndarray,
    group: np.ndarray,
    classes: tuple[int, int],
    *,
    normal: np.ndarray,
    offset: float,
    scale: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heights above a plane of the rows of two classes, grouped by a non-negative id.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The cloud, input units.
    cls : (N,) ndarray of int
        Class of each row; rows of ``classes[0]`` or ``classes[1]`` count.
    group : (N,) ndarray of int
        Group (plant) of each row; negative rows do not count.
    classes : (int, int)
    normal, offset, scale
        Height of a row: ``(points @ normal + offset) * scale``.

    Returns
    -------
    ids : (G,) ndarray of int64
        The groups that occur among the counted rows, or may (every id up to the largest when
        the ids are dense), ascending.
    heights : (M,) ndarray of float64
        The counted rows' heights, group by group in the order of ``ids``, each group's rows in
        cloud order.
    starts : (G + 1,) ndarray of int64
        Group ``ids[k]`` holds ``heights[starts[k]:starts[k + 1]]``.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    group = np.asarray(group)
    cls = np.asarray(cls)
    if len(pts) != len(group) or len(pts) != len(cls):
        raise ValueError(f"points, cls and group differ in length: {len(pts)}, {len(cls)}, {len(group)}")
    top = int(group.max(initial=-1))
    if top < 4 * len(group) + 1024:  # dense ids (a plant per id): one counting sort
        ids = np.arange(top + 1, dtype=np.int64)
        dense = group
    else:  # sparse ids (a third-party stage's hashes, say): renumbered first
        ids, dense = np.unique(group, return_inverse=True)
        dense = dense.reshape(-1) - int(np.searchsorted(ids, 0))  # negative ids stay negative
        ids = ids[ids >= 0].astype(np.int64)
    h, starts = _grouped_heights(
        pts,
        cls,
        dense,
        cls.dtype.type(classes[0]),
        cls.dtype.type(classes[1]),
        np.asarray(normal, dtype=np.float64).reshape(3),
        float(offset),
        float(scale),
        len(ids),
    )
    return ids, h, starts


@numba.njit(cache=True, nogil=True)
def _soil_in_marked_cells(
    points, cls, want, scale, basis, normal, offset, lo0, lo1, cell, mark
):  # pragma: no cover - compiled
    n = points.shape[0]
    nx, ny = mark.shape
    b00, b01, b02 = basis[0, 0], basis[0, 1], basis[0, 2]
    b10, b11, b12 = basis[1, 0], basis[1, 1], basis[1, 2]
    keep = np.zeros(n, np.bool_)
    count = 0
    for i in range(n):
        if cls[i] != want:
            continue
        x, y, z = points[i, 0] * scale, points[i, 1] * scale, points[i, 2] * scale
        u = x * b00 + y * b01 + z * b02
        v = x * b10 + y * b11 + z * b12
        a = np.floor((u - lo0) / cell)
        b = np.floor((v - lo1) / cell)
        if a >= 0 and b >= 0 and a < nx and b < ny and mark[int(a), int(b)]:
            keep[i] = True
            count += 1
    plan = np.empty((count, 2), np.float64)
    h = np.empty(count, np.float64)
    n0, n1, n2 = normal[0], normal[1], normal[2]
    k = 0
    for i in range(n):
        if keep[i]:
            x, y, z = points[i, 0] * scale, points[i, 1] * scale, points[i, 2] * scale
            plan[k, 0] = x * b00 + y * b01 + z * b02
            plan[k, 1] = x * b10 + y * b11 + z * b12
            h[k] = (points[i, 0] * n0 + points[i, 1] * n1 + points[i, 2] * n2 + offset) * scale
            k += 1
    return plan, h


def soil_in_marked_cells(
    points: np.ndarray,
    cls: np.ndarray,
    soil_class: int,
    *,
    scale: float,
    basis: np.ndarray,
    normal: np.ndarray,
    offset: float,
    lo: np.ndarray,
    cell: float,
    mark: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The rows of ``soil_class`` whose plan position falls in a marked cell: plan coordinates and heights.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The cloud, input units.
    cls : (N,) ndarray of int
    soil_class : int
    scale : float
        Metres per input unit.
    basis : (2, 3) ndarray of float
        In-plane axes: a row's plan coordinates are ``(points * scale) @ basis.T``.
    normal, offset
        A row's height is ``(points @ normal + offset) * scale``.
    lo : (2,) ndarray of float
        Plan coordinates of the grid's corner.
    cell : float
        Cell width, metres.
    mark : (I, J) ndarray of bool
        The marked cells.

    Returns
    -------
    plan : (M, 2) ndarray of float64
    heights : (M,) ndarray of float64
        The kept rows, in cloud order.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    cls = np.asarray(cls)
    lo = np.asarray(lo, dtype=np.float64).reshape(2)
    return _soil_in_marked_cells(
        pts,
        cls,
        cls.dtype.type(soil_class),
        float(scale),
        np.ascontiguousarray(basis, dtype=np.float64).reshape(2, 3),
        np.asarray(normal, dtype=np.float64).reshape(3),
        float(offset),
        float(lo[0]),
        float(lo[1]),
        float(cell),
        np.ascontiguousarray(mark, dtype=np.bool_),
    )
