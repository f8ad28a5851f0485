"""Projection on the ground plane (Eq. 7) and the projected leaf area A_PGL on an occupancy grid.

Zermas et al. 2017, Section III-C: the lattice vertices are projected with ``T = I - n n^T``
and the projected area is the occupied cells of a grid laid over them (here the lattice
triangles are rasterised, so the union of the projected leaves counts once).

References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba
import numpy as np

from laiflow.geometry._core.checks import unit_vector

__all__ = [
    "DEFAULT_CELL_SIZE_M",
    "OccupancyResult",
    "occupancy_area",
    "plane_basis",
    "project_to_plane",
]

logger = logging.getLogger(__name__)

#: Default occupancy cell for corn leaves, metres (its accuracy: docs/method.md, Projected area).
DEFAULT_CELL_SIZE_M = 0.003

#: Largest grid accepted (cells); beyond it ask for a coarser cell.
_MAX_CELLS = 400_000_000


def project_to_plane(points: np.ndarray, *, normal: np.ndarray) -> np.ndarray:
    """Orthogonal projection onto the plane through the origin with normal `normal`.

    Applies ``T = I - n n^T`` (Eq. 7) with `n` normalised.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    normal : (3,) ndarray of float

    Returns
    -------
    (N, 3) ndarray of float
        Projected points (a new array), in the units of `points`.

    Examples
    --------
    >>> project_to_plane(np.array([[1.0, 2.0, 3.0]]), normal=np.array([0.0, 0.0, 2.0]))
    array([[1., 2., 0.]])
    """
    pts = np.asarray(points, dtype=np.float64)
    n = unit_vector(normal)
    t = np.eye(3) - np.outer(n, n)
    return pts @ t


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two orthonormal in-plane axes ``(u, v)`` with ``u x v = n``.

    Deterministic: `u` is built from the world axis least aligned with `n`.

    Parameters
    ----------
    normal : (3,) ndarray of float

    Returns
    -------
    (2, 3) ndarray of float
        Rows `u` and `v`; in-plane coordinates of points are ``points @ basis.T``.
    """
    n = unit_vector(normal)
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(n)))] = 1.0
    u = np.cross(axis, n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return np.stack([u, v])


@dataclass(frozen=True, eq=False)
class OccupancyResult:
    """Projected area on an occupancy grid.

    Attributes
    ----------
    area_m2 : float
        Occupied cells x ``cell_size**2``: square metres when the triangles
        are in metres (squared input units otherwise).
    grid : (H, W) ndarray of bool
        ``grid[j, i]`` is the cell whose centre has in-plane coordinates
        ``origin + ((i + 0.5), (j + 0.5)) * cell_size``.
    origin : (2,) ndarray of float
        In-plane ``(u, v)`` coordinates of the grid corner.
    cell_size : float
        Side of a cell, in the units of the triangles.
    basis : (2, 3) ndarray of float
        The in-plane axes used (:func:`plane_basis`).
    """

    area_m2: float
    grid: np.ndarray
    origin: np.ndarray
    cell_size: float
    basis: np.ndarray


@numba.njit(cache=True, nogil=True)
def rasterise(local: np.ndarray, grid: np.ndarray) -> None:  # pragma: no cover - compiled
    """Mark every cell of `grid` whose centre is inside (or on the edge of) a triangle of `local`.

    `local` (T, 3, 2) is in cell-centre index space (the centre of cell ``(j, i)`` is the point
    ``(i, j)``). Scanline: each row ``j`` a triangle crosses is cut by its edges at ``y = j``
    (``t = (y - p_y) / (q_y - p_y)``, ``x = p_x + t (q_x - p_x)``, horizontal edges skipped), and
    the cells from ``ceil(min x)`` to ``floor(max x)`` are set. One pass over the triangles, the
    grid written only where a triangle is: a field's grid is tens of millions of cells and mostly
    empty.
    """
    height, width = grid.shape
    for k in range(local.shape[0]):
        ymin = min(local[k, 0, 1], local[k, 1, 1], local[k, 2, 1])
        ymax = max(local[k, 0, 1], local[k, 1, 1], local[k, 2, 1])
        j0 = max(int(np.ceil(ymin)), 0)
        j1 = min(int(np.floor(ymax)), height - 1)
        for j in range(j0, j1 + 1):
            y = float(j)
            xmin, xmax = np.inf, -np.inf
            for e in range(3):
                px, py = local[k, e, 0], local[k, e, 1]
                qx, qy = local[k, (e + 1) % 3, 0], local[k, (e + 1) % 3, 1]
                if qy == py or y < min(py, qy) or y > max(py, qy):
                    continue
                x = px + (y - py) / (qy - py) * (qx - px)
                xmin = min(xmin, x)
                xmax = max(xmax, x)
            i0 = max(np.ceil(xmin), 0.0)
            i1 = min(np.floor(xmax), width - 1.0)
            if i1 >= i0:
                grid[j, int(i0) : int(i1) + 1] = True


def occupancy_area(
    triangles: np.ndarray,
    *,
    normal: np.ndarray,
    cell_size: float = DEFAULT_CELL_SIZE_M,
) -> OccupancyResult:
    """Area of the union of triangles projected onto the plane with normal `normal`.

    The triangles are projected with ``T = I - n n^T`` (Eq. 7), expressed in
    the in-plane basis of :func:`plane_basis`, and rasterised by scanline: a
    cell is occupied when its centre lies inside (or on the edge of) at least
    one projected triangle. Overlaps count once, so this is the A_PGL of the
    paper. The grid lattice is anchored at multiples of `cell_size`.

    Parameters
    ----------
    triangles : (T, 3, 3) ndarray of float
        Vertex coordinates, metres (or any unit, then `cell_size` in it too).
    normal : (3,) ndarray of float
        Ground normal.
    cell_size : float
        Cell side; default :data:`DEFAULT_CELL_SIZE_M` (3 mm), chosen for
        corn leaves.

    Returns
    -------
    OccupancyResult

    Notes
    -----
    Work is O(cells the triangles cover + H x W) in one compiled pass, memory one
    byte per cell. Triangles whose projection is degenerate (zero area, e.g.
    vertical ones) occupy nothing.

    Examples
    --------
    A unit square tilted up along x, as two triangles, and the same overlapping a
    copy shifted by half its side (the overlap counts once):

    >>> sq = np.array([[[0, 0, 0.0], [1, 0, 0.5], [1, 1, 0.5]], [[0, 0, 0.0], [1, 1, 0.5], [0, 1, 0.0]]])
    >>> up = np.array([0.0, 0.0, 1.0])
    >>> round(occupancy_area(sq, normal=up, cell_size=0.01).area_m2, 4)
    1.0
    >>> round(occupancy_area(np.vstack([sq, sq + [0.5, 0, 0]]), normal=up, cell_size=0.01).area_m2, 4)
    1.5
    """
    tris = np.asarray(triangles, dtype=np.float64)
    if tris.ndim != 3 or tris.shape[1:] != (3, 3):
        raise ValueError(f"triangles must be a (T, 3, 3) array, got shape {tris.shape}")
    if not np.isfinite(tris).all():
        raise ValueError("triangles contain NaN or Inf coordinates; drop those triangles first")
    if not (cell_size > 0 and np.isfinite(cell_size)):
        raise ValueError(f"cell_size must be > 0, got {cell_size}")
    c = float(cell_size)
    basis = plane_basis(normal)
    uv = tris @ basis.T  # (T, 3, 2)
    a = uv[:, 1] - uv[:, 0]
    b = uv[:, 2] - uv[:, 0]
    area2 = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    scale = np.abs(uv).max() if uv.size else 0.0
    uv = uv[area2 > 1e-12 * max(scale, c) ** 2]
    if len(uv) == 0:
        return OccupancyResult(0.0, np.zeros((0, 0), dtype=bool), np.zeros(2), c, basis)
    lo = np.floor(uv.reshape(-1, 2).min(axis=0) / c) * c
    hi = uv.reshape(-1, 2).max(axis=0)
    width, height = (np.floor((hi - lo) / c).astype(np.int64) + 1).tolist()
    if width * height > _MAX_CELLS:
        raise ValueError(
            f"occupancy grid of {width} x {height} cells at cell_size {c:g} is too large; use a larger cell_size"
        )
    local = (uv - lo) / c - 0.5  # cell-centre index space: centre of cell i is at i
    grid = np.zeros((height, width), dtype=bool)
    rasterise(np.ascontiguousarray(local), grid)
    area = float(grid.sum()) * c * c
    logger.debug("occupancy: %d triangles, %d x %d cells of %g, area %.6g", len(uv), height, width, c, area)
    return OccupancyResult(area, grid, lo, c, basis)
