"""Projection on the ground plane (Eq. 7) and the projected leaf area A_PGL on an occupancy grid."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from laiflow.geometry.spacing import unit_vector

__all__ = [
    "DEFAULT_CELL_SIZE_M",
    "OccupancyResult",
    "occupancy_area",
    "plane_basis",
    "project_to_plane",
]

logger = logging.getLogger(__name__)

#: Default occupancy cell for corn leaves, metres. At 3 mm the projected area
#: of single tapered leaf strips 3-10 cm wide, 30-90 cm long, at random
#: azimuths is within 0.6 % of the exact area (sd 0.24 %, 60 leaves; 5 mm
#: gives up to 1.8 %); unions of many leaves do better as errors average.
#: A 1 m x 1 m plot is ~1.1e5 cells.
DEFAULT_CELL_SIZE_M = 0.003

#: Largest grid accepted (cells); beyond it ask for a coarser cell.
_MAX_CELLS = 400_000_000
#: (triangle, row) spans cut per batch (2**21 made ~100 MB temporaries, slower on a field;
#: 2**16 to 2**18 within 10 % of each other).
_SPAN_BATCH = 1 << 16
#: Cells per band of the difference array that marks the spans (2 MB of int64).
_BAND_CELLS = 1 << 18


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


def _spans(tri: np.ndarray, yc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x-interval of each 2-D triangle `tri` (M, 3, 2) cut by the line ``y = yc`` (M,)."""
    p = tri
    q = np.roll(tri, -1, axis=1)
    py, qy = p[..., 1], q[..., 1]
    y = yc[:, None]
    lo_y, hi_y = np.minimum(py, qy), np.maximum(py, qy)
    valid = (y >= lo_y) & (y <= hi_y) & (qy != py)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (y - py) / (qy - py)
    x = p[..., 0] + t * (q[..., 0] - p[..., 0])
    xmin = np.where(valid, x, np.inf).min(axis=1)
    xmax = np.where(valid, x, -np.inf).max(axis=1)
    return xmin, xmax


def _fill_bands(grid: np.ndarray, rows: np.ndarray, i0: np.ndarray, i1: np.ndarray) -> None:
    """Mark the cells ``grid[r, i0:i1]`` of every span (row ``r``), the spans in any order.

    A difference array (+1 at the start of a span, -1 past its end, summed along
    the row) is made a band of rows at a time, in one buffer of about
    :data:`_BAND_CELLS` cells: a field's grid is tens of millions of cells and
    mostly empty, so a whole-grid count array cost more in memory traffic than
    the spans themselves, and the bands with no span are skipped. The spans are
    grouped by band with a radix sort of 16-bit band numbers (their order
    within a band does not matter).
    """
    height, width = grid.shape
    band = max(1, _BAND_CELLS // (width + 1))
    n_bands = -(-height // band)
    which = rows // band
    order = np.argsort(which.astype(np.uint16) if n_bands <= 1 << 16 else which, kind="stable")
    rows, i0, i1 = rows[order], i0[order], i1[order]
    starts = np.searchsorted(which[order], np.arange(n_bands + 1), side="left")
    for r0, s0, s1 in zip(range(0, height, band), starts[:-1], starts[1:]):
        if s0 == s1:
            continue
        nr = min(band, height - r0)
        size = nr * (width + 1)
        at = (rows[s0:s1] - r0).astype(np.int64) * (width + 1)
        diff = np.bincount(at + i0[s0:s1], minlength=size) - np.bincount(at + i1[s0:s1], minlength=size)
        grid[r0 : r0 + nr] = np.cumsum(diff.reshape(nr, width + 1), axis=1)[:, :width] > 0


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
    Work and memory are O(T x rows per triangle + H x W); 1e5 leaf triangles
    at 5 mm take a fraction of a second. Triangles whose projection is
    degenerate (zero area, e.g. vertical ones) occupy nothing.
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
    ymin = local[..., 1].min(axis=1)
    ymax = local[..., 1].max(axis=1)
    j0 = np.maximum(np.ceil(ymin), 0).astype(np.int64)
    j1 = np.minimum(np.floor(ymax), height - 1).astype(np.int64)
    nrows = np.maximum(j1 - j0 + 1, 0)
    cum = np.concatenate([[0], np.cumsum(nrows)])
    # batches of triangles holding about _SPAN_BATCH (triangle, row) spans
    cuts = np.searchsorted(cum, np.arange(0, cum[-1] + _SPAN_BATCH, _SPAN_BATCH), side="left")
    cuts = np.unique(np.clip(cuts, 0, len(nrows)))
    span_rows, span_lo, span_hi = [], [], []
    for t_lo, t_hi in zip(cuts[:-1], cuts[1:]):
        counts = nrows[t_lo:t_hi]
        if counts.sum() == 0:
            continue
        tri_idx = np.repeat(np.arange(t_lo, t_hi), counts)
        first = np.repeat(cum[t_lo:t_hi] - cum[t_lo], counts)
        rows = j0[tri_idx] + (np.arange(tri_idx.size) - first)
        xmin, xmax = _spans(local[tri_idx], rows.astype(np.float64))
        i0 = np.maximum(np.ceil(xmin), 0)
        i1 = np.minimum(np.floor(xmax), width - 1)
        ok = i1 >= i0
        span_rows.append(rows[ok].astype(np.int32))
        span_lo.append(i0[ok].astype(np.int32))
        span_hi.append(i1[ok].astype(np.int32) + 1)
    grid = np.zeros((height, width), dtype=bool)
    if span_rows:
        _fill_bands(grid, np.concatenate(span_rows), np.concatenate(span_lo), np.concatenate(span_hi))
    area = float(grid.sum()) * c * c
    logger.debug("occupancy: %d triangles, %d x %d cells of %g, area %.6g", len(uv), height, width, c, area)
    return OccupancyResult(area, grid, lo, c, basis)
