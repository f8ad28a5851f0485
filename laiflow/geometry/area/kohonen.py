"""The paper's leaf area: a Kohonen Self-Organized Map lattice and the sum of its triangles.

Zermas et al. 2017, Section III-C and Fig. 7/9 [1]_: an ``R x C`` lattice of nodes is trained on
the leaf's points by Kohonen's algorithm [2]_ and, once converged, every lattice square is split
into the triangles 1 -> 2 -> 3 and 3 -> 4 -> 1 whose areas are summed
(:func:`laiflow.geometry.area.lattice.lattice_area`). Nothing but the trained lattice is
measured. The paper gives the algorithm and the area rule, not its settings; every default here
that it does not give is marked *our choice* and was chosen on the ``tune`` scenes
(``make_scene(layout="exp1".."exp6", seed=0)``, truth-labelled leaves; ``docs/method.md``,
Leaf area, The paper's SOM).

Two corrections of the plain SOM's known failure modes, each behind a switch, move only the
lattice's own nodes, so the lattice stays the thing whose area is summed:

* ``border`` (shrinkage): a converged node is about the centroid of the points it wins, so the
  border nodes sit about half a cell inside the outline, and the lattice's area falls short by
  that strip all round. Each border node is moved along its outward lattice direction to the
  data's border, estimated from its own points: along that direction they fill the cell from
  half-way to the inner neighbour out to the margin, so the margin lies ``sqrt(3)`` standard
  deviations past their mean (the edge of a uniform spread; no fitted constant).
* ``unfold`` (folding): where the lattice doubles back over itself a square's normal points
  against its neighbours' and the fold is counted twice. Nodes of such squares are replaced by
  the mean of their pairs of opposite lattice neighbours (Laplacian steps, at most
  :data:`UNFOLD_STEPS`; a border node keeps to the border) until no square is flipped.

References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
.. [2] T. Kohonen, *Self-Organizing Maps*, 3rd ed. Berlin: Springer, 2001.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numba
import numpy as np
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.checks import as_points
from laiflow.geometry.area.batch_som import batch_som, pca_grid
from laiflow.geometry.area.lattice import lattice_area

__all__ = ["KOHONEN_DEFAULTS", "UNFOLD_STEPS", "KohonenResult", "kohonen_area", "kohonen_lattice", "unfold_lattice"]

#: Defaults of the paper's SOM. The paper gives none of these numbers ("The grid, also known as
#: lattice, provides flexibility in that its granularity is controlled at will by the user"): all
#: are our choice, measured on the tune scenes (docs/method.md, Leaf area, The paper's SOM).
KOHONEN_DEFAULTS: dict[str, Any] = {
    # lattice nodes along the leaf's first principal axis x across it (our choice, on tune: with the
    # border correction 40 x 7 measured closest; 20 x 5 -9 to -12 %, 50 x 9 +1 to +4 % total)
    "rows": 40,
    "cols": 7,
    # "batch" (Kohonen's batch map) or "online" (one point per step); our choice, on tune (online:
    # totals -31 to -37 %, batch -19 to -24 %, plain; with the border correction -4 to -12 against -2 to +1 %)
    "mode": "batch",
    # training passes over the points (our choice, on tune: 30 raised the totals by 0.4-1.2 points
    # for 1.5x the time, 15 on 3000 points lowered them by 0.3-0.8)
    "epochs": 20,
    # Gaussian neighbourhood radius, lattice steps: start (None: half the larger lattice side) and
    # end, shrinking geometrically; our choice, on tune (end 0.4: the nodes follow the noise, totals
    # +1 to +7 %; 0.6: the lattice shrinks, -2 to -5 %, with the border correction)
    "sigma_start": None,
    "sigma_end": 0.5,
    # learning rate of the online mode, start and end, decaying geometrically (Kohonen's usual
    # 0.5 -> 0.01; our choice, not tuned); the batch map has none
    "lr_start": 0.5,
    "lr_end": 0.01,
    # best-matching nodes of the batch mode: "exact" (the nearest node, Kohonen's rule) or "walk"
    # (1.6x less CPU, totals within 0.8 points on tune); exact, to be the paper's SOM
    "search": "exact",
    # points trained on: a uniform random subset of at most this many (our choice, for speed: 14
    # points per node of the 40 x 7 lattice; 2000 lowered the tune totals by about 0.5 points)
    "max_points": 4000,
}

#: Most Laplacian steps of the fold correction (our choice: a fold a few squares wide goes in a
#: few steps; a lattice still flipped after this many is left as it is and flagged).
UNFOLD_STEPS = 20


@dataclass(frozen=True)
class KohonenResult:
    """Area of one leaf by the paper's SOM lattice.

    Attributes
    ----------
    area_m2 : float
        Sum of the areas of the two triangles of every lattice square.
    lattice : (R, C, 3) ndarray of float, metres
        The lattice whose area is summed.
    diagnostics : dict
        ``shape``, ``n_points``, ``n_used``, ``area_trained_m2`` (the lattice as trained),
        ``flipped_squares`` (before the fold correction), ``quantisation_m``, ``flags``.
    """

    area_m2: float
    lattice: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)


@numba.njit(cache=True, nogil=True)
def _online(
    pts: np.ndarray, w: np.ndarray, order: np.ndarray, rows: int, cols: int, s0: float, s1: float, a0: float, a1: float
) -> None:  # pragma: no cover - compiled
    """Kohonen's online rule, in place on ``w`` (K, 3): for each point in ``order`` move every node
    toward it by ``lr h``, ``h`` the Gaussian of the lattice distance to the point's best node."""
    k = rows * cols
    steps = order.shape[0]
    for t in range(steps):
        f = t / max(steps - 1, 1)
        sg = s0 * (s1 / s0) ** f
        lr = a0 * (a1 / a0) ** f
        p = order[t]
        px, py, pz = pts[p, 0], pts[p, 1], pts[p, 2]
        best, b = np.inf, 0
        for j in range(k):
            dx, dy, dz = w[j, 0] - px, w[j, 1] - py, w[j, 2] - pz
            d = dx * dx + dy * dy + dz * dz
            if d < best:
                best, b = d, j
        br, bc = b // cols, b % cols
        reach = int(3.0 * sg) + 1
        inv = -0.5 / (sg * sg)
        for r in range(max(br - reach, 0), min(br + reach + 1, rows)):
            for c in range(max(bc - reach, 0), min(bc + reach + 1, cols)):
                g = lr * np.exp(inv * ((r - br) ** 2 + (c - bc) ** 2))
                j = r * cols + c
                w[j, 0] += g * (px - w[j, 0])
                w[j, 1] += g * (py - w[j, 1])
                w[j, 2] += g * (pz - w[j, 2])


def kohonen_lattice(
    points: np.ndarray,
    *,
    rows: int = KOHONEN_DEFAULTS["rows"],
    cols: int = KOHONEN_DEFAULTS["cols"],
    init: Literal["pca", "random"] = "pca",
    mode: Literal["batch", "online"] = KOHONEN_DEFAULTS["mode"],
    epochs: int = KOHONEN_DEFAULTS["epochs"],
    sigma_start: float | None = KOHONEN_DEFAULTS["sigma_start"],
    sigma_end: float = KOHONEN_DEFAULTS["sigma_end"],
    lr_start: float = KOHONEN_DEFAULTS["lr_start"],
    lr_end: float = KOHONEN_DEFAULTS["lr_end"],
    search: Literal["exact", "walk"] = KOHONEN_DEFAULTS["search"],
    rng: np.random.Generator | int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Train a Kohonen SOM lattice on points.

    Parameters
    ----------
    points : (N, 3) ndarray of float
    rows, cols : int
        Lattice nodes along the first and the second principal axis (at least 2 each).
    init : {"pca", "random"}
        A flat regular grid on the points' two principal axes, spanning +-sqrt(3) standard
        deviations (the "initial lattice (red grid)" of Fig. 9), or nodes drawn from the points.
    mode : {"batch", "online"}
        Kohonen's batch map (every node the neighbourhood-weighted mean of the points, per epoch)
        or the online rule (one point at a time, learning rate decaying).
    epochs : int
        Passes over the points.
    sigma_start, sigma_end : float
        Gaussian neighbourhood radius in lattice steps at the start and the end, geometric in
        between; ``sigma_start`` None is half the larger lattice side.
    lr_start, lr_end : float
        Learning rate of the online mode at the start and the end, geometric in between.
    search : {"exact", "walk"}
        Batch mode: every point's best-matching node, the nearest, each epoch (Kohonen's rule;
        :func:`~laiflow.geometry.area.batch_som.exact_bmu`), or, after the first epoch, by walking
        the lattice from the previous one to the nearest of its 8 neighbours until none is nearer
        (1.6x less CPU; the nearest node wherever the distance has a single minimum around the
        point).
    rng : numpy.random.Generator or int or None
        Seeds the random init and the online mode's point order.

    Returns
    -------
    lattice : (rows, cols, 3) ndarray of float
    bmu : (N,) ndarray of int
        Best-matching node (flat ``i * cols + j``) of every point on the final lattice.
    """
    pts = as_points(points)
    if rows < 2 or cols < 2:
        raise UsageError(f"the SOM lattice needs at least 2 x 2 nodes, got {rows} x {cols}")
    if init not in ("pca", "random"):
        raise UsageError(f"init must be 'pca' or 'random', got {init!r}")
    if mode not in ("batch", "online"):
        raise UsageError(f"mode must be 'batch' or 'online', got {mode!r}")
    if search not in ("exact", "walk"):
        raise UsageError(f"search must be 'exact' or 'walk', got {search!r}")
    if len(pts) < 3:
        raise InputError(f"a leaf of {len(pts)} points has no surface to fit a SOM to; pass at least 3 points")
    gen = np.random.default_rng(rng)
    s0 = max(rows, cols) / 2.0 if sigma_start is None else float(sigma_start)
    s1 = float(sigma_end)
    if not (s0 > 0 and s1 > 0):
        raise UsageError(f"neighbourhood radii must be positive, got {s0} and {s1}")
    if init == "pca":
        w0 = pca_grid(pts, (rows, cols))
    else:
        w0 = pts[gen.choice(len(pts), rows * cols, replace=len(pts) < rows * cols)].reshape(rows, cols, 3)
    if mode == "batch":
        return batch_som(pts, w0, iterations=epochs, sigma=(s0, s1), local=search == "walk")
    if not (0 < lr_end <= lr_start <= 1):
        raise UsageError(f"learning rates must satisfy 0 < lr_end <= lr_start <= 1, got {lr_start} and {lr_end}")
    w = np.ascontiguousarray(w0.reshape(-1, 3), dtype=np.float64)
    order = np.concatenate([gen.permutation(len(pts)) for _ in range(max(int(epochs), 1))]).astype(np.int64)
    _online(np.ascontiguousarray(pts, dtype=np.float64), w, order, rows, cols, s0, s1, float(lr_start), float(lr_end))
    _, bmu = cKDTree(w).query(pts)
    return w.reshape(rows, cols, 3), bmu.astype(np.int64)


def _normals(w: np.ndarray) -> np.ndarray:
    """Unit normal of every square (its diagonals' cross product), (R-1, C-1, 3)."""
    n = np.cross(w[1:, 1:] - w[:-1, :-1], w[:-1, 1:] - w[1:, :-1])
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def _flipped(w: np.ndarray) -> np.ndarray:
    """Squares whose normal points against the area-weighted mean normal of their 3 x 3 neighbourhood."""
    n = _normals(w)
    m = n.copy()
    r, c = n.shape[:2]
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == dc == 0:
                continue
            src = n[max(dr, 0) : r + min(dr, 0), max(dc, 0) : c + min(dc, 0)]
            m[max(-dr, 0) : r + min(-dr, 0), max(-dc, 0) : c + min(-dc, 0)] += src
    return np.einsum("ijk,ijk->ij", n, m) < 0


def unfold_lattice(w: np.ndarray, *, steps: int = UNFOLD_STEPS) -> tuple[np.ndarray, int]:
    """Remove folds: nodes of flipped squares move to the mean of their opposite lattice neighbours.

    Parameters
    ----------
    w : (R, C, 3) ndarray of float
    steps : int
        Most Laplacian steps.

    Returns
    -------
    lattice : (R, C, 3) ndarray of float
        A copy, unfolded.
    flipped : int
        Squares still flipped at the end (0 when the fold is gone).
    """
    w = np.array(w, dtype=np.float64)
    r, c, _ = w.shape
    for _ in range(steps):
        bad = _flipped(w)
        if not bad.any():
            return w, 0
        move = np.zeros((r, c), bool)
        move[:-1, :-1] |= bad
        move[:-1, 1:] |= bad
        move[1:, :-1] |= bad
        move[1:, 1:] |= bad
        # the mean of the pairs of opposite neighbours a node has (along its row, its column or
        # both): a border node has only the pair along the border, so it stays on it (a plain
        # neighbour mean would pull the border in)
        acc = np.zeros_like(w)
        cnt = np.zeros((r, c, 1))
        acc[1:-1] += 0.5 * (w[:-2] + w[2:])
        cnt[1:-1] += 1
        acc[:, 1:-1] += 0.5 * (w[:, :-2] + w[:, 2:])
        cnt[:, 1:-1] += 1
        move &= cnt[..., 0] > 0
        w[move] = acc[move] / cnt[move]
    return w, int(_flipped(w).sum())


def _border_to_data(w: np.ndarray, pts: np.ndarray, bmu: np.ndarray) -> np.ndarray:
    """Each border node moved along its outward lattice direction to the edge of its own points.

    Along the outward direction ``d`` (from the inner neighbour to the node) a border node's points
    spread from half-way to the inner neighbour out to the margin; the margin is taken as the edge
    of a uniform spread, ``sqrt(3)`` standard deviations past their mean. Nodes winning fewer than
    3 points keep their place. Corner nodes move along both of their directions.
    """
    w = np.array(w, dtype=np.float64)
    r, c, _ = w.shape
    k = r * c
    order = np.argsort(bmu, kind="stable")
    starts = np.searchsorted(bmu[order], np.arange(k + 1))
    sides = [((0, j), (1, j)) for j in range(c)] + [((r - 1, j), (r - 2, j)) for j in range(c)]
    sides += [((i, 0), (i, 1)) for i in range(r)] + [((i, c - 1), (i, c - 2)) for i in range(r)]
    for node, inner in sides:
        flat = node[0] * c + node[1]
        own = pts[order[starts[flat] : starts[flat + 1]]]
        if len(own) < 3:
            continue
        d = w[node] - w[inner]
        nd = np.linalg.norm(d)
        if nd < 1e-12:
            continue
        d /= nd
        proj = own @ d
        w[node] += (proj.mean() + np.sqrt(3.0) * proj.std() - w[node] @ d) * d
    return w


def kohonen_area(
    points: np.ndarray,
    *,
    rows: int = KOHONEN_DEFAULTS["rows"],
    cols: int = KOHONEN_DEFAULTS["cols"],
    init: Literal["pca", "random"] = "pca",
    mode: Literal["batch", "online"] = KOHONEN_DEFAULTS["mode"],
    epochs: int = KOHONEN_DEFAULTS["epochs"],
    sigma_start: float | None = KOHONEN_DEFAULTS["sigma_start"],
    sigma_end: float = KOHONEN_DEFAULTS["sigma_end"],
    lr_start: float = KOHONEN_DEFAULTS["lr_start"],
    lr_end: float = KOHONEN_DEFAULTS["lr_end"],
    search: Literal["exact", "walk"] = KOHONEN_DEFAULTS["search"],
    max_points: int = KOHONEN_DEFAULTS["max_points"],
    border: bool = False,
    unfold: bool = False,
    rng: np.random.Generator | int | None = 0,
) -> KohonenResult:
    """One-sided area of a leaf as the paper computes it: the triangle sum of a trained SOM lattice.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    rows, cols, init, mode, epochs, sigma_start, sigma_end, lr_start, lr_end, search
        As :func:`kohonen_lattice`.
    max_points : int
        Train on a uniform random subset of at most this many points.
    border : bool
        Move the border nodes to the data's border (the shrinkage correction).
    unfold : bool
        Smooth flipped squares away (the folding correction).
    rng : numpy.random.Generator or int or None

    Returns
    -------
    KohonenResult

    Examples
    --------
    3000 points spread evenly over a flat 50 x 8 cm blade (0.04 m2): the plain lattice shrinks
    inside the outline, its border moved to the data's border does not:

    >>> gen = np.random.default_rng(0)
    >>> leaf = np.c_[gen.random((3000, 2)) * [0.5, 0.08], np.zeros(3000)]
    >>> round(kohonen_area(leaf).area_m2, 4), round(kohonen_area(leaf, border=True).area_m2, 4)
    (0.0304, 0.0389)
    """
    pts = as_points(points)
    gen = np.random.default_rng(rng)
    n = len(pts)
    if max_points < 3:
        raise UsageError(f"max_points must be at least 3, got {max_points}")
    used = pts[np.sort(gen.choice(n, max_points, replace=False))] if n > max_points else pts
    w, bmu = kohonen_lattice(
        used,
        rows=rows,
        cols=cols,
        init=init,
        mode=mode,
        epochs=epochs,
        sigma_start=sigma_start,
        sigma_end=sigma_end,
        lr_start=lr_start,
        lr_end=lr_end,
        search=search,
        rng=gen,
    )
    diag: dict[str, Any] = {
        "shape": (rows, cols),
        "n_points": n,
        "n_used": len(used),
        "area_trained_m2": lattice_area(w),
        "quantisation_m": float(np.mean(np.linalg.norm(used - w.reshape(-1, 3)[bmu], axis=1))),
        "flipped_squares": int(_flipped(w).sum()),
        "flags": [],
    }
    if unfold and diag["flipped_squares"]:
        w, left = unfold_lattice(w)
        if left:
            diag["flags"].append("folded")
        _, bmu = cKDTree(w.reshape(-1, 3)).query(used)
    if border:
        w = _border_to_data(w, used, np.asarray(bmu, dtype=np.int64))
    return KohonenResult(lattice_area(w), w, diag)
