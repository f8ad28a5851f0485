"""The batch SOM itself: lattice shape, the vectorised batch training and the plain PCA grid.

:func:`batch_som` is the vectorised batch SOM of :mod:`laiflow.geometry.area.som`:
each epoch assigns every point to its best-matching unit (a cKDTree over the
nodes), then sets every node to the Gaussian-neighbourhood-weighted mean of
the points (separable along rows and columns); the neighbourhood radius
shrinks geometrically. :func:`default_shape` picks the lattice shape of a leaf.

With ``local=True`` (the leaf-frame SOM) only the first epoch searches the
cKDTree (none does when a ``start`` guess of the units is given): later ones walk the
lattice from each point's previous unit to the nearest of its 8 neighbours until none is
nearer (:func:`walk_bmu`, compiled by numba: a per-point loop that numpy cannot express
without gathering 9x the data). A lattice initialised on the leaf and smoothed moves a
fraction of a cell per epoch, so the walk takes a step or two; it is the tree's answer
wherever the distance to the lattice has a single minimum around the point (how often,
and what it saves, in ``docs/method.md``, Leaf area).


MiniSom's (online) training in its place, from the same start lattice for as
many epochs, makes :func:`~laiflow.geometry.area.som.leaf_surface_area` 70-300x
slower on 2000-point leaves for no closer areas (``benchmarks/library_choices.py``).

References
----------
.. [1] T. Kohonen, *Self-Organizing Maps*, 3rd ed. Berlin: Springer, 2001 (the batch map).
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.thinning import workers_for

__all__ = ["COLUMNS", "MIN_POINTS_PER_NODE", "MIN_ROWS", "batch_som", "default_shape", "pca_grid"]

#: Columns across the blade (odd: the middle column runs on the midrib, the crease of a V fold).
COLUMNS = 7
#: Fewest rows along the blade (a disc's ends need them, see docs/method.md, Leaf area).
MIN_ROWS = 21
#: Fewest points per node on average (fewer and the nodes follow the sampling noise).
MIN_POINTS_PER_NODE = 8


def default_shape(length_m: float, width_m: float, n_points: int) -> tuple[int, int]:
    """Lattice shape for a leaf: rows along the midrib, :data:`COLUMNS` across.

    Cells are about square (``R - 1 = (C - 1) L / W`` for the mean width
    ``W``), with at least :data:`MIN_ROWS` rows and at most as many as keep
    :data:`MIN_POINTS_PER_NODE` points per node.

    Parameters
    ----------
    length_m, width_m : float
        Midrib length and mean width, metres.
    n_points : int
        Points the lattice is trained on.

    Returns
    -------
    (int, int)
        Rows R and columns C.

    Examples
    --------
    >>> default_shape(0.5, 0.08, 3000), default_shape(0.1, 0.1, 100)
    ((39, 7), (21, 7))
    """
    c = COLUMNS
    want = 1 + round((c - 1) * length_m / max(width_m, 1e-12))
    cap = max(MIN_ROWS, n_points // (MIN_POINTS_PER_NODE * c))
    return int(np.clip(want, MIN_ROWS, cap)), c


def _gauss(n: int, sigma: float) -> np.ndarray:
    i = np.arange(n)
    return np.exp(-0.5 * ((i[:, None] - i[None, :]) / sigma) ** 2)


@numba.njit(cache=True, nogil=True)
def walk_bmu(
    points: np.ndarray, nodes: np.ndarray, rows: int, cols: int, bmu: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Move every ``bmu[i]`` (flat ``r * cols + c``) to the nearest node of its 3 x 3 lattice neighbourhood
    until it stays."""
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        b = bmu[i]
        dx, dy, dz = nodes[b, 0] - px, nodes[b, 1] - py, nodes[b, 2] - pz
        best = dx * dx + dy * dy + dz * dz
        while True:
            r = b // cols
            c = b - r * cols
            nb = b
            for rr in range(max(r - 1, 0), min(r + 2, rows)):
                for cc in range(max(c - 1, 0), min(c + 2, cols)):
                    k = rr * cols + cc
                    dx, dy, dz = nodes[k, 0] - px, nodes[k, 1] - py, nodes[k, 2] - pz
                    d = dx * dx + dy * dy + dz * dz
                    if d < best:
                        best, nb = d, k
            if nb == b:
                break
            b = nb
        bmu[i] = b


def batch_som(
    points: np.ndarray,
    init: np.ndarray,
    *,
    iterations: int = 6,
    sigma: tuple[float, float] = (1.0, 0.5),
    local: bool = False,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Train a batch SOM lattice.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        Training points (metres).
    init : (R, C, 3) ndarray of float
        Initial lattice (not modified).
    iterations : int
        Epochs.
    sigma : (float, float)
        Neighbourhood radius (in lattice steps) of the first and last epoch;
        geometric in between.
    local : bool
        Find the best-matching units of the epochs after the first by walking
        the lattice from the previous ones (:func:`walk_bmu`) instead of a
        cKDTree search (for a lattice initialised on the points' surface).
    start : (N,) ndarray of int, optional
        With ``local``: a guess of every point's unit on ``init`` (flat
        index), walked to the nearest node in the first epoch too (the leaf
        frame knows each point's row and column), so no epoch searches a tree.

    Returns
    -------
    lattice : (R, C, 3) ndarray of float
    bmu : (N,) ndarray of int
        Best-matching node (flat index ``i * C + j``) of every point for the
        final lattice.
    """
    w = np.array(init, dtype=np.float64)
    r, c, _ = w.shape
    k = r * c
    s0, s1 = sigma
    pts = np.ascontiguousarray(points, dtype=np.float64)
    bmu = None
    if start is not None:
        if not local:
            raise ValueError("start needs local=True")
        bmu = np.array(start, dtype=np.int64).clip(0, k - 1)
        if bmu.shape != (len(pts),):
            raise ValueError(f"start must hold one unit per point ({len(pts)}), got shape {bmu.shape}")
    for e in range(max(int(iterations), 0)):
        sg = s0 * (s1 / s0) ** (e / max(iterations - 1, 1))
        bmu = _units(pts, w, bmu if local else None)
        cnt = np.bincount(bmu, minlength=k).reshape(r, c)
        sums = np.stack([np.bincount(bmu, pts[:, d], minlength=k) for d in range(3)], -1).reshape(r, c, 3)
        hr, hc = _gauss(r, sg), _gauss(c, sg)
        # separable neighbourhood: rows then columns (num = Hr S Hc^T per coordinate)
        both = np.concatenate([sums, cnt[..., None].astype(float)], axis=-1)
        both = (hr @ both.reshape(r, -1)).reshape(r, c, 4)
        both = np.matmul(hc, both)  # (r, c, 4): hc applied along the columns of every row
        num, den = both[..., :3], both[..., 3]
        ok = den > 1e-12 * den.max()
        w[ok] = num[ok] / den[ok, None]
    return w, _units(pts, w, bmu if local else None)


def _units(points: np.ndarray, w: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
    """Best-matching unit of every point: ``prev`` walked in place to the lattice ``w`` when given, else a
    cKDTree search."""
    r, c, _ = w.shape
    if prev is not None:
        walk_bmu(points, np.ascontiguousarray(w.reshape(r * c, 3)), r, c, prev)
        return prev
    _, bmu = cKDTree(w.reshape(r * c, 3)).query(points, workers=workers_for(len(points)))
    return bmu.astype(np.int64, copy=False)


def pca_grid(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The plain initialisation: a flat grid on the two principal axes (+-sqrt(3) sigma)."""
    mu = points.mean(axis=0)
    val, vec = np.linalg.eigh(np.cov((points - mu).T))
    a1, a2 = vec[:, 2] * np.sqrt(3 * val[2]), vec[:, 1] * np.sqrt(3 * val[1])
    u = np.linspace(-1, 1, shape[0])[:, None, None]
    v = np.linspace(-1, 1, shape[1])[None, :, None]
    return mu + u * a1 + v * a2
