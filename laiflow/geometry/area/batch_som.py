"""The batch SOM itself: lattice shape, the vectorised batch training and the plain PCA grid.

:func:`batch_som` is the vectorised batch SOM of :mod:`laiflow.geometry.area.som`:
each epoch assigns every point to its best-matching unit (the exact nearest node,
:func:`exact_bmu`), then sets every node to the Gaussian-neighbourhood-weighted mean of
the points (separable along rows and columns); the neighbourhood radius
shrinks geometrically. :func:`default_shape` picks the lattice shape of a leaf.

:func:`exact_bmu` (compiled by numba) is a KD-tree's answer without the tree: it searches the
tile of :data:`BMU_TILE` x :data:`BMU_TILE` lattice nodes holding each point's unit of the last
epoch, then every tile whose bounding box could hold a nearer node, so it is exact whatever the
lattice's shape; with a cKDTree built and queried every epoch instead, ``area.som`` (40 x 7
nodes, 4000 points) took 3.2x as long per leaf (``docs/performance.md``, Per-leaf estimator time).

With ``local=True`` (the leaf-frame SOM) only the first epoch searches exactly
(none does when a ``start`` guess of the units is given): later ones walk the
lattice from each point's previous unit to the nearest of its 8 neighbours until none is
nearer (:func:`walk_bmu`, compiled by numba: a per-point loop that numpy cannot express
without gathering 9x the data). A lattice initialised on the leaf and smoothed moves a
fraction of a cell per epoch, so the walk takes a step or two; it is the exact answer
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

__all__ = ["BMU_TILE", "COLUMNS", "MIN_POINTS_PER_NODE", "MIN_ROWS", "batch_som", "default_shape", "pca_grid"]

#: Columns across the blade (odd: the middle column runs on the midrib, the crease of a V fold).
COLUMNS = 7
#: Fewest rows along the blade (a disc's ends need them, see docs/method.md, Leaf area).
MIN_ROWS = 21
#: Fewest points per node on average (fewer and the nodes follow the sampling noise).
MIN_POINTS_PER_NODE = 8
#: Side of the square tiles of lattice nodes whose bounding boxes :func:`exact_bmu` prunes with,
#: nodes (for speed only: the answer is the nearest node whatever the tile; 4 the fastest of 2, 3
#: and 4 on the 40 x 7 lattice of ``area.som``, on 6 leaves of the 1 M-point benchmark scene:
#: 2 took 1.5x and 3 1.4x as long).
BMU_TILE = 4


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


def _gauss(n: int, sigmas: np.ndarray) -> np.ndarray:
    """The Gaussian neighbourhood matrices of a lattice side of ``n`` nodes, one per radius: (E, n, n)."""
    i = np.arange(n)
    return np.exp(-0.5 * ((i[:, None] - i[None, :])[None] / np.asarray(sigmas, dtype=float)[:, None, None]) ** 2)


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


@numba.njit(cache=True, nogil=True)
def exact_bmu(
    points: np.ndarray, nodes: np.ndarray, rows: int, cols: int, bmu: np.ndarray, guess: bool
) -> None:  # pragma: no cover - compiled
    """Every point's nearest node, in place on ``bmu`` (flat ``r * cols + c``): exact, ties to the lowest index.

    The lattice is cut into tiles of :data:`BMU_TILE` x :data:`BMU_TILE` nodes, each with its
    nodes' bounding box. A point's nodes are searched tile by tile: first the tile of its ``bmu``
    (``guess``: the unit of the last epoch) or else the tile whose box is nearest, then every tile
    whose box is no farther than the nearest node found so far. A tile left out holds no nearer
    node: its nodes are inside its box, and the squared distance to the box, computed with the same
    operations as a node's, is no larger than any of theirs in floating point too (rounding is
    monotone; tiles up to 1e-12 relative past the nearest node are searched as well, to leave no
    rounding doubt). So the guess decides how many tiles are searched, never the answer, and every
    node at the least distance is compared: the lowest index wins a tie, as ``numpy.argmin``
    picks (a KD-tree's pick among exactly tied nodes depends on its build).
    """
    k = rows * cols
    tt = BMU_TILE * BMU_TILE
    tr = (rows + BMU_TILE - 1) // BMU_TILE
    tc = (cols + BMU_TILE - 1) // BMU_TILE
    nt = tr * tc
    # the nodes tile by tile, one coordinate per array (a tile's distances in one vectorised loop);
    # the slots of a tile cut by the lattice's edge stay at infinity
    tx, ty, tz = np.full((nt, tt), np.inf), np.full((nt, tt), np.inf), np.full((nt, tt), np.inf)
    tid = np.full((nt, tt), k, np.int64)
    lo, hi = np.full((3, nt), np.inf), np.full((3, nt), -np.inf)
    for j in range(k):
        r, c = j // cols, j % cols
        t = r // BMU_TILE * tc + c // BMU_TILE
        m = (r % BMU_TILE) * BMU_TILE + c % BMU_TILE
        tx[t, m], ty[t, m], tz[t, m], tid[t, m] = nodes[j, 0], nodes[j, 1], nodes[j, 2], j
        for d in range(3):
            lo[d, t] = min(lo[d, t], nodes[j, d])
            hi[d, t] = max(hi[d, t], nodes[j, d])
    lx, ly, lz, ux, uy, uz = lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
    lb = np.empty(nt)
    dd = np.empty(tt)
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for t in range(nt):  # squared distance to every tile's box
            ex = max(max(lx[t] - px, px - ux[t]), 0.0)
            ey = max(max(ly[t] - py, py - uy[t]), 0.0)
            ez = max(max(lz[t] - pz, pz - uz[t]), 0.0)
            lb[t] = ex * ex + ey * ey + ez * ez
        if guess:
            g = bmu[i]
            first = (g // cols) // BMU_TILE * tc + (g % cols) // BMU_TILE
        else:
            first = int(np.argmin(lb))
        best, b = np.inf, k
        for s in range(-1, nt):
            t = first if s < 0 else s
            if (s >= 0 and t == first) or lb[t] > best * (1.0 + 1e-12):
                continue
            x, y, z = tx[t], ty[t], tz[t]
            dmin = np.inf
            for m in range(tt):
                dx, dy, dz = x[m] - px, y[m] - py, z[m] - pz
                d = dx * dx + dy * dy + dz * dz
                dd[m] = d
                dmin = min(dmin, d)
            if dmin <= best:
                ids = tid[t]
                q = k
                for m in range(tt):
                    if dd[m] == dmin and ids[m] < q:
                        q = ids[m]
                if dmin < best or q < b:
                    best, b = dmin, q
        bmu[i] = b


@numba.njit(cache=True, nogil=True)
def _accumulate(points: np.ndarray, bmu: np.ndarray, k: int) -> np.ndarray:  # pragma: no cover - compiled
    """Per node: the sums of its points' coordinates and their count, (k, 4), added in point order
    (as ``numpy.bincount`` adds them, so the sums are the same to the bit)."""
    out = np.zeros((k, 4))
    for i in range(points.shape[0]):
        j = bmu[i]
        out[j, 0] += points[i, 0]
        out[j, 1] += points[i, 1]
        out[j, 2] += points[i, 2]
        out[j, 3] += 1.0
    return out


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
        the lattice from the previous ones (:func:`walk_bmu`) instead of the
        exact search (:func:`exact_bmu`; for a lattice initialised on the points' surface).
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
    sg = np.array([s0 * (s1 / s0) ** (e / max(iterations - 1, 1)) for e in range(max(int(iterations), 0))])
    hrs, hcs = _gauss(r, sg), _gauss(c, sg)
    for hr, hc in zip(hrs, hcs):
        bmu = _units(pts, w, bmu, local)
        # separable neighbourhood: rows then columns (num = Hr S Hc^T per coordinate), on the
        # per-node coordinate sums and point counts side by side
        both = (hr @ _accumulate(pts, bmu, k).reshape(r, -1)).reshape(r, c, 4)
        both = np.matmul(hc, both)  # (r, c, 4): hc applied along the columns of every row
        num, den = both[..., :3], both[..., 3]
        ok = den > 1e-12 * den.max()
        w[ok] = num[ok] / den[ok, None]
    return w, _units(pts, w, bmu, local)


def _units(points: np.ndarray, w: np.ndarray, prev: np.ndarray | None, local: bool) -> np.ndarray:
    """Best-matching unit of every point: ``prev`` walked to the lattice ``w`` (``local``), else the exact
    nearest node (:func:`exact_bmu`, ``prev`` its first guess when given)."""
    r, c, _ = w.shape
    nodes = np.ascontiguousarray(w.reshape(r * c, 3))
    if local and prev is not None:
        walk_bmu(points, nodes, r, c, prev)
        return prev
    out = np.zeros(len(points), np.int64) if prev is None else prev
    exact_bmu(points, nodes, r, c, out, prev is not None)
    return out


def pca_grid(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The plain initialisation: a flat grid on the two principal axes (+-sqrt(3) sigma)."""
    mu = points.mean(axis=0)
    val, vec = np.linalg.eigh(np.cov((points - mu).T))
    a1, a2 = vec[:, 2] * np.sqrt(3 * val[2]), vec[:, 1] * np.sqrt(3 * val[1])
    u = np.linspace(-1, 1, shape[0])[:, None, None]
    v = np.linspace(-1, 1, shape[1])[None, :, None]
    return mu + u * a1 + v * a2
