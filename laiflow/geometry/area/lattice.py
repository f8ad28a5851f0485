"""Area of a quadrilateral lattice (the SOM "membrane" of Zermas et al. 2017, Section III-C, Fig. 7).

A lattice is an ``(R, C, 3)`` array of vertices, row ``i`` and column ``j``.
Each square ``(i, j)`` has its four vertices numbered clockwise from the top
left: 1 = ``(i, j)``, 2 = ``(i, j+1)``, 3 = ``(i+1, j+1)``, 4 = ``(i+1, j)``,
and is split into triangle a = 1 -> 2 -> 3 and triangle b = 3 -> 4 -> 1, as in the paper.
A ``cells`` mask, (R-1, C-1) bool, keeps only some squares (those over the leaf); None keeps all.

References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["cell_areas", "lattice_area", "lattice_triangles", "triangle_areas"]


def _check(vertices: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[0] < 2 or v.shape[1] < 2:
        raise ValueError(f"lattice vertices must be an (R, C, 3) array with R, C >= 2, got shape {v.shape}")
    return v


def lattice_triangles(vertices: np.ndarray, cells: np.ndarray | None = None) -> np.ndarray:
    """Split every square of the lattice into its two triangles.

    Parameters
    ----------
    vertices : (R, C, 3) ndarray of float
        Lattice vertex positions (any length unit).
    cells : (R-1, C-1) ndarray of bool, optional
        Squares to keep (default all).

    Returns
    -------
    triangles : (2 (R-1) (C-1), 3, 3) ndarray of float
        Triangle a (1 -> 2 -> 3) of every square in row-major square order,
        followed by triangle b (3 -> 4 -> 1) of every square in the same order.
    """
    v = _check(vertices)
    v1, v2 = v[:-1, :-1], v[:-1, 1:]
    v3, v4 = v[1:, 1:], v[1:, :-1]
    a = np.stack([v1, v2, v3], axis=-2).reshape(-1, 3, 3)
    b = np.stack([v3, v4, v1], axis=-2).reshape(-1, 3, 3)
    if cells is not None:
        keep = np.asarray(cells, dtype=bool).reshape(-1)
        a, b = a[keep], b[keep]
    return np.concatenate([a, b])


def triangle_areas(triangles: np.ndarray) -> np.ndarray:
    """Area of each triangle.

    Parameters
    ----------
    triangles : (T, 3, 3) ndarray of float
        Vertex coordinates of each triangle.

    Returns
    -------
    areas : (T,) ndarray of float, squared units of the coordinates
    """
    t = np.asarray(triangles, dtype=np.float64)
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def lattice_area(vertices: np.ndarray, cells: np.ndarray | None = None) -> float:
    """Sum of the areas of the lattice triangles (Section III-C).

    Parameters
    ----------
    vertices : (R, C, 3) ndarray of float
        Lattice vertex positions, metres (or any unit).
    cells : (R-1, C-1) ndarray of bool, optional
        Squares to count (default all).

    Returns
    -------
    float
        Area in squared units of `vertices`.

    Examples
    --------
    A flat 3 x 3 lattice of unit squares' corners, and its first square alone:

    >>> x, y = np.meshgrid(np.arange(3.0), np.arange(3.0))
    >>> lattice = np.stack([x, y, np.zeros_like(x)], axis=-1)
    >>> lattice_area(lattice), lattice_area(lattice, np.array([[True, False], [False, False]]))
    (4.0, 1.0)
    """
    a, b = _doubled_halves(_check(vertices))
    if cells is not None:
        keep = np.asarray(cells, dtype=bool)
        return 0.5 * float(a[keep].sum() + b[keep].sum())
    return 0.5 * float(a.sum() + b.sum())


def cell_areas(vertices: np.ndarray) -> np.ndarray:
    """Area of each square of the lattice, its two triangles' (:func:`lattice_area` per square).

    Parameters
    ----------
    vertices : (R, C, 3) ndarray of float

    Returns
    -------
    (R-1, C-1) ndarray of float, squared units of `vertices`

    Examples
    --------
    >>> x, y = np.meshgrid(np.arange(3.0), np.arange(2.0))
    >>> cell_areas(np.stack([x, 2 * y, np.zeros_like(x)], axis=-1)).tolist()
    [[2.0, 2.0]]
    """
    a, b = _doubled_halves(_check(vertices))
    return 0.5 * (a + b)


def _doubled_halves(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twice the areas of every square's triangles a (1 -> 2 -> 3) and b (3 -> 4 -> 1), each (R-1, C-1):
    ``norm(cross(v2 - v1, v3 - v1))`` and ``norm(cross(v3 - v1, v4 - v1))``, compiled (:func:`_halves`)."""
    return _halves(np.ascontiguousarray(v))


@numba.njit(cache=True, nogil=True)
def _halves(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """:func:`_doubled_halves` in one loop, numpy's arithmetic: ``np.cross``'s ``a1 b2 - a2 b1`` per
    component, ``np.linalg.norm``'s square root of the three squares summed left to right."""
    r, c = v.shape[0] - 1, v.shape[1] - 1
    a = np.empty((r, c))
    b = np.empty((r, c))
    for i in range(r):
        for j in range(c):
            x1, y1, z1 = v[i, j, 0], v[i, j, 1], v[i, j, 2]
            p0, p1, p2 = v[i, j + 1, 0] - x1, v[i, j + 1, 1] - y1, v[i, j + 1, 2] - z1  # v2 - v1
            d0, d1, d2 = v[i + 1, j + 1, 0] - x1, v[i + 1, j + 1, 1] - y1, v[i + 1, j + 1, 2] - z1  # v3 - v1
            q0, q1, q2 = v[i + 1, j, 0] - x1, v[i + 1, j, 1] - y1, v[i + 1, j, 2] - z1  # v4 - v1
            c0, c1, c2 = p1 * d2 - p2 * d1, p2 * d0 - p0 * d2, p0 * d1 - p1 * d0
            a[i, j] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            c0, c1, c2 = d1 * q2 - d2 * q1, d2 * q0 - d0 * q2, d0 * q1 - d1 * q0
            b[i, j] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    return a, b
