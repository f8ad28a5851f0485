"""The batch SOM itself: lattice shape, the vectorised batch training and the plain PCA grid.

:func:`batch_som` is the vectorised batch SOM of :mod:`laiflow.geometry.som`:
each epoch assigns every point to its best-matching unit (a cKDTree over the
nodes), then sets every node to the Gaussian-neighbourhood-weighted mean of
the points (separable along rows and columns); the neighbourhood radius
shrinks geometrically. :func:`default_shape` picks the lattice shape of a leaf.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry.thinning import workers_for

__all__ = ["COLUMNS", "MIN_ROWS", "MIN_POINTS_PER_NODE", "default_shape", "batch_som"]

#: Columns across the blade (odd: the middle column runs on the midrib, the crease of a V fold).
COLUMNS = 7
#: Fewest rows along the blade (a disc's ends need them: with the grading below the
#: trapezoid error of 21 rows on a disc is -0.45 %, -1.2 % with 21 even rows).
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
    """
    c = COLUMNS
    want = 1 + int(round((c - 1) * length_m / max(width_m, 1e-12)))
    cap = max(MIN_ROWS, n_points // (MIN_POINTS_PER_NODE * c))
    return int(np.clip(want, MIN_ROWS, cap)), c


def _gauss(n: int, sigma: float) -> np.ndarray:
    i = np.arange(n)
    return np.exp(-0.5 * ((i[:, None] - i[None, :]) / sigma) ** 2)


def batch_som(points: np.ndarray, init: np.ndarray, *, iterations: int = 6,
              sigma: tuple[float, float] = (1.0, 0.5)) -> tuple[np.ndarray, np.ndarray]:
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
    for e in range(max(int(iterations), 0)):
        sg = s0 * (s1 / s0) ** (e / max(iterations - 1, 1))
        _, bmu = cKDTree(w.reshape(k, 3)).query(points, workers=workers_for(len(points)))
        cnt = np.bincount(bmu, minlength=k).reshape(r, c)
        sums = np.stack([np.bincount(bmu, points[:, d], minlength=k) for d in range(3)], -1).reshape(r, c, 3)
        hr, hc = _gauss(r, sg), _gauss(c, sg)
        # separable neighbourhood: rows then columns (num = Hr S Hc^T per coordinate)
        both = np.concatenate([sums, cnt[..., None].astype(float)], axis=-1)
        both = (hr @ both.reshape(r, -1)).reshape(r, c, 4)
        both = np.matmul(hc, both)  # (r, c, 4): hc applied along the columns of every row
        num, den = both[..., :3], both[..., 3]
        ok = den > 1e-12 * den.max()
        w[ok] = num[ok] / den[ok, None]
    _, bmu = cKDTree(w.reshape(k, 3)).query(points, workers=workers_for(len(points)))
    return w, bmu


def _pca_grid(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The plain initialisation: a flat grid on the two principal axes (+-sqrt(3) sigma)."""
    mu = points.mean(axis=0)
    val, vec = np.linalg.eigh(np.cov((points - mu).T))
    a1, a2 = vec[:, 2] * np.sqrt(3 * val[2]), vec[:, 1] * np.sqrt(3 * val[1])
    u = np.linspace(-1, 1, shape[0])[:, None, None]
    v = np.linspace(-1, 1, shape[1])[None, :, None]
    return mu + u * a1 + v * a2
