"""laiflow's leaf area (the ``area.leaf_surface`` stage): the outline's width over a fitted leaf surface.

This began as the paper's SOM lattice [1]_ [2]_ with three fixes (now four), and with its defaults the final
lattice is no longer the SOM's: the side columns are put on the measured outline (plus the
margin-blur offset), the end rows on the robust base and tip, the columns re-spread and every
node put on the leaf frame's fitted smooth mid-surface; the batch SOM only decides where the
rows fall along the midrib. What it computes is the width of the leaf's outline integrated over
the fitted mid-surface, as a triangle sum (:func:`laiflow.geometry.area.lattice.lattice_area`).
The paper's SOM itself is :mod:`laiflow.geometry.area.kohonen` (the ``area.som`` stage).

The three ways a plain SOM gets the area wrong, and what this estimator does instead (and a fourth, blur):

1. *Folding.* A flat PCA grid cannot follow a drooping or curved blade: the
   lattice crumples and its triangle sum can reach several times the true
   area. Fix: initialise in the leaf's own frame
   (:mod:`laiflow.geometry.leaf.fit`), rows along the midrib from base to
   tip, columns across between the measured margins, so the lattice starts
   on the surface and cannot fold.
2. *Shrinking.* A converged SOM node is the (neighbourhood-weighted) centroid
   of its Voronoi cell, so the border nodes sit about half a cell inside the
   outline and the Gaussian neighbourhood pulls them in further. Fix: after
   training, every border node is moved along the surface, outward, to the
   data's border: the side columns slide across, at their own ``s``, to the
   leaf outline (the alpha-shape boundary of the unrolled points pushed out
   by its mean half-cell gap, :func:`laiflow.geometry.leaf.outline.outline_edges`),
   the end rows go to the robust base and tip
   (:func:`~laiflow.geometry.leaf.margins.robust_end`, immune to a few floaters).
3. *Thickness.* Multi-view-stereo leaves are slabs a few mm thick; a lattice
   that follows the noise measures a rough surface. Fix: points off the slab
   are not used, the batch SOM sits at the middle of the slab (nodes are
   means), and the final nodes are put on the leaf frame's smooth
   mid-surface (``h = 0``) at the SOM rows, the columns evenly re-spread
   between the corrected margins with the middle one on the midrib (the
   crease of a V fold), so the area is the surface's, not the noise's.
4. *Blur.* A thick scan (pose error doubling each view's surface, strong depth noise) blurs the
   points past the margins by as much as the blade is wide, and the outline follows them. Fix:
   the blur is measured normal to the surface, where ruffles do not count
   (:func:`~laiflow.geometry.leaf.blur.normal_noise`), taken as the in-surface blur too, and the
   side columns are moved in by what makes the outline's mean width, over the middle of the leaf,
   the blur-deconvolved band width (:func:`_deblur_offset`).

The SOM itself (:mod:`laiflow.geometry.area.batch_som`) is a vectorised batch SOM [3]_:
each epoch assigns every point to its best-matching unit, then sets every node to the
Gaussian-neighbourhood-weighted mean of the points (separable along rows and columns);
the neighbourhood radius shrinks geometrically. The frame and the outline are fitted
once per leaf and shared (``fit=``, :class:`~laiflow.geometry.leaf.outline.LeafFit`); a
dense leaf is measured on its working set
(:func:`~laiflow.geometry.leaf.working_set.working_set`), so the cost stops growing with
density.

Holes: by default (``holes="fill"``) gaps inside the leaf are taken as
missing texture (the common case in MVS clouds) and the lattice spans them,
as in the paper. ``holes="keep"`` subtracts the interior gaps found by
:func:`laiflow.geometry.leaf.outline.leaf_outline` (holes wider than its alpha disc).

What each fix is worth, on primitives and on the synthetic scenes' leaves, and the
timings, are in ``docs/method.md`` (Leaf area).

References
----------
.. [1] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
.. [2] T. Kohonen, "Self-organized formation of topologically correct feature maps,"
   *Biological Cybernetics*, vol. 43, no. 1, pp. 59-69, 1982.
.. [3] T. Kohonen, *Self-Organizing Maps*, 3rd ed. Berlin: Springer, 2001 (the batch map).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Literal

import numba
import numpy as np

from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.checks import as_points
from laiflow.geometry.area.batch_som import batch_som, default_shape, pca_grid
from laiflow.geometry.area.lattice import cell_areas, lattice_area
from laiflow.geometry.leaf.blur import deconvolved_width, normal_noise
from laiflow.geometry.leaf.margins import band_edges
from laiflow.geometry.leaf.model import LeafFrame
from laiflow.geometry.leaf.outline import LeafFit, Outline, fit_once, outline_edges
from laiflow.geometry.leaf.ruffle import cell_factors, ruffle_factors

__all__ = ["GRADING", "LeafSurfaceResult", "leaf_surface_area", "som_lattice", "supported_cells"]

logger = logging.getLogger(__name__)

#: Row grading toward base and tip, where outlines turn fastest: rows at
#: ``u - GRADING sin(2 pi u) / (2 pi)`` of the length for even ``u`` (end cells 0.2 of the mean).
GRADING = 0.8

#: Part of the leaf (relative arc length from the base) whose bands set the blur offset of
#: :func:`_deblur_offset`: the ends are left out, where the width changes within a band and the
#: uniform-strip model of :func:`~laiflow.geometry.leaf.blur.deconvolved_width` fails (0.1-0.9 of
#: the length; not tuned, sensitivity on ``tune`` in docs/method.md).
DEBLUR_SPAN = (0.1, 0.9)

#: Inlier points per band in :func:`_deblur_offset` (60: the band width's quantiles to a few % of
#: the width; not tuned), between :data:`DEBLUR_BANDS` bands.
DEBLUR_POINTS_PER_BAND = 60

#: Fewest and most bands of :func:`_deblur_offset` (4, 20: not tuned).
DEBLUR_BANDS = (4, 20)


@dataclass(frozen=True)
class LeafSurfaceResult:
    """Area of one leaf by the leaf-surface lattice.

    Attributes
    ----------
    area_m2 : float
        Sum of the lattice triangle areas (minus holes with ``holes="keep"``).
    lattice : (R, C, 3) ndarray of float, metres
        Final lattice, row 0 at the leaf base.
    diagnostics : dict
        ``shape``, ``n_points``, ``n_used`` (points on the slab), ``spacing_m``,
        ``thickness_m`` (robust sigma of h), ``area_som_m2`` (lattice before the
        border fix), ``area_border_m2`` (before projection), ``hole_area_m2``,
        ``quantisation_m`` (mean point-to-node distance).
    """

    area_m2: float
    lattice: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)


def _row_edges(s: np.ndarray, t: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean margins of the bands centred on lattice rows at ``rows`` (NaN-free)."""
    mid = 0.5 * (rows[1:] + rows[:-1])
    bounds = np.concatenate([[-np.inf], mid, [np.inf]])
    left, right, _ = band_edges(s, t, bounds, min_points=6)
    for e in (left, right):
        bad = ~np.isfinite(e)
        if bad.all():
            raise InputError("too few points across the leaf to find its margins; pass a denser leaf")
        e[bad] = np.interp(rows[bad], rows[~bad], e[~bad])
    return left, right


def frame_grid(fr: LeafFrame, s: np.ndarray, t: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Lattice on the leaf surface (rows from base to tip, columns between the margins), and each point's node on it.

    The node of a point (flat index) is the lattice row nearest its ``s`` and
    the column nearest its ``t`` between that row's margins: the start of the
    lattice walk in :func:`batch_som`.
    """
    r, c = shape
    u = np.linspace(0.0, 1.0, r)
    rows = fr.base_s + fr.length_m * (u - GRADING * np.sin(2 * np.pi * u) / (2 * np.pi))
    left, right = _row_edges(s, t, rows)
    tt = left[:, None] + (right - left)[:, None] * np.linspace(0, 1, c)[None, :]
    ss = np.repeat(rows[:, None], c, axis=1)
    i = np.searchsorted(0.5 * (rows[1:] + rows[:-1]), s)
    width = np.maximum(right - left, 1e-12)[i]
    j = np.clip(np.rint((c - 1) * (t - left[i]) / width), 0, c - 1).astype(np.int64)
    return fr.to_world(ss.ravel(), tt.ravel()).reshape(r, c, 3), i * c + j


def _respread(nt: np.ndarray) -> np.ndarray:
    """Columns evenly spread between each row's margins, the middle one on the midrib (t = 0).

    On the mid-surface the lattice only discretises the blade: even columns
    keep the chords short, and a column on the midrib keeps the crease of a
    V fold (where the profile has its kink) out of the middle of a cell.
    """
    c = nt.shape[1]
    left, right = nt[:, :1], nt[:, -1:]
    if c % 2 == 0:
        return left + (right - left) * np.linspace(0.0, 1.0, c)[None, :]
    m = c // 2
    mid = np.clip(0.0, left, right)
    half = np.linspace(0.0, 1.0, m + 1)[None, :]
    return np.concatenate([left + (mid - left) * half, (mid + (right - mid) * half)[:, 1:]], axis=1)


def _border_fix(ns: np.ndarray, nt: np.ndarray, outline: Outline, base_s: float, tip_s: float) -> None:
    """Move the border nodes (leaf coordinates ``ns``, ``nt``, (R, C), in place) to the data's border.

    Side-column nodes slide across, at their own ``s``, to the margin of the
    leaf outline (:func:`~laiflow.geometry.leaf.outline.outline_edges`: the
    alpha-shape boundary pushed out by its mean half-cell gap). The end rows
    go to the robust base and tip, spread over the outline's widest cut 1 to
    4 boundary gaps inside its end (a blunt end keeps its width, a pointed tip
    or a disc's end nearly closes).
    """
    c = ns.shape[1]
    ns[0, :], ns[-1, :] = base_s, tip_s
    bs = outline.st[np.unique(outline.boundary), 0]
    # widest cut just inside each end (1 to 4 gaps in: past the corner cuts of a blunt end)
    depth = outline.gap_m * np.array([1.0, 2.0, 4.0])
    pl, pr = outline_edges(outline, np.concatenate([bs.min() + depth, bs.max() - depth]))
    wid = np.where(np.isfinite(pr - pl), pr - pl, -np.inf).reshape(2, 3)
    pick = np.argmax(wid, axis=1) + np.array([0, 3])
    el, er = pl[pick], pr[pick]
    inner = np.concatenate([ns[1:-1, 0], ns[1:-1, -1]])
    il, ir = outline_edges(outline, inner)
    m = len(inner) // 2
    left, right = il[:m], ir[m:]
    for e, q in ((left, ns[1:-1, 0]), (right, ns[1:-1, -1])):
        bad = ~np.isfinite(e)
        if bad.all():
            raise InputError("the leaf outline misses the lattice rows; pass a denser leaf")
        e[bad] = np.interp(q[bad], q[~bad], e[~bad])
    nt[1:-1, 0], nt[1:-1, -1] = left, right
    for row, lo, hi in ((0, el[0], er[0]), (-1, el[1], er[1])):
        if not (np.isfinite(lo) and np.isfinite(hi)):
            lo, hi = nt[row, 0], nt[row, -1]
        nt[row, :] = np.linspace(lo, hi, c)


def _deblur_offset(
    s: np.ndarray, t: np.ndarray, h: np.ndarray, fr: LeafFrame, outline: Outline, sigma: float | None = None
) -> tuple[float, float]:
    """Inward offset that brings the outline's mean width to the blur-deconvolved width, and the blur sigma.

    The blur sigma is the points' normal spread about their neighbours (:func:`normal_noise`,
    taken as the in-surface blur too: an isotropic blur). The middle of the leaf
    (:data:`DEBLUR_SPAN`) is cut into bands; each band's robust width
    (:func:`~laiflow.geometry.leaf.margins.band_edges`, its outer quantiles) is deconvolved
    (:func:`deconvolved_width`), and the offset is half the mean excess of the outline's width
    (:func:`outline_edges`, at the band centres) over those widths. It replaces, in effect, the
    margin-blur offset (:func:`~laiflow.geometry.leaf.margins.margin_blur`), which needs a plateau
    of density inside the margin that a blur comparable with the half-width leaves nowhere, and
    which a ruffled margin fools; on a sharp scan both are about 0. ``sigma``: that normal spread
    when the leaf frame's fit measured it already (``LeafCoords.normal_noise_m``).
    """
    sigma = normal_noise(s, t, h) if sigma is None else float(sigma)
    n_bands = int(np.clip(len(s) // DEBLUR_POINTS_PER_BAND, *DEBLUR_BANDS))
    a, b = DEBLUR_SPAN
    bounds = fr.base_s + fr.length_m * np.linspace(a, b, n_bands + 1)
    left, right, _ = band_edges(s, t, bounds, min_points=10)
    centres = 0.5 * (bounds[1:] + bounds[:-1])
    ol, orr = outline_edges(outline, centres)
    wd = deconvolved_width(right - left, sigma)
    ok = np.isfinite(wd) & np.isfinite(orr - ol)
    if ok.sum() < 2:
        return 0.0, sigma
    d = 0.5 * ((orr - ol)[ok] - wd[ok])
    off = float(np.mean(d))
    # Wiener shrinkage by the offset's own standard error (band to band): an offset within its
    # sampling noise (a sharp scan, where outline and band widths differ only by noise) is mostly
    # left out, one well above it (a blurred scan) is taken whole
    se2 = float(np.var(d, ddof=1)) / len(d)
    return off * off * off / max(off * off + se2, 1e-300), sigma


def _shrink(nt: np.ndarray, offset: float) -> None:
    """Move the side columns of ``nt`` (R, C, in place) inward by ``offset`` (negative: outward), never crossing."""
    left, right = nt[:, 0].copy(), nt[:, -1].copy()
    half = 0.5 * (right - left)
    d = np.minimum(offset, half)
    nt[:, 0], nt[:, -1] = left + d, right - d


def som_lattice(
    points: np.ndarray,
    *,
    shape: tuple[int, int] | None = None,
    iterations: int = 6,
    init: Literal["frame", "pca"] = "frame",
    midrib: np.ndarray | None = None,
    rng: np.random.Generator | int | None = 0,
) -> np.ndarray:
    """Train the SOM lattice of one leaf (no border fix, no projection).

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    shape : (int, int), optional
        ``(R, C)``; default :func:`default_shape`.
    iterations : int
        Batch epochs.
    init : {"frame", "pca"}
        Leaf-frame initialisation (default) or the plain flat PCA grid (with
        the plain schedule: neighbourhood from half the lattice to one node).
    midrib : (M, 3) ndarray of float, optional
        Midrib polyline, base first.
    rng : numpy.random.Generator or int or None
        Seeds the leaf frame.

    Returns
    -------
    (R, C, 3) ndarray of float, metres
    """
    return _train(as_points(points), shape=shape, iterations=iterations, init=init, midrib=midrib, rng=rng)[0]


def _train(
    pts: np.ndarray,
    *,
    shape: tuple[int, int] | None,
    iterations: int,
    init: str,
    midrib: np.ndarray | None,
    rng: np.random.Generator | int | None,
    fit: LeafFit | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, LeafFrame | None, LeafFit | None]:
    if init not in ("frame", "pca"):
        raise UsageError(f"init must be 'frame' or 'pca', got {init!r}")
    if init == "pca":
        if shape is None:
            ext = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(pts.T))[::-1][:2], 1e-30) * 12)
            shape = default_shape(ext[0], ext[1], len(pts))
        w, bmu = batch_som(pts, pca_grid(pts, shape), iterations=max(iterations, 20), sigma=(max(shape) / 2.0, 1.0))
        return w, bmu, np.ones(len(pts), bool), None, None
    fit = fit_once(pts, midrib=midrib, rng=rng) if fit is None else fit.check(len(pts))
    fr, lc = fit.frame, fit.coords
    use = lc.inlier
    if shape is None:
        nb = 12
        left, right, _ = band_edges(lc.s[use], lc.t[use], np.linspace(fr.base_s, fr.tip_s, nb + 1))
        width = float(np.nanmean(right - left)) if np.isfinite(right - left).any() else fr.length_m
        shape = default_shape(fr.length_m, width, int(use.sum()))
    r, c = int(shape[0]), int(shape[1])
    if r < 2 or c < 2:
        raise UsageError(f"lattice shape must be at least (2, 2), got {shape}")
    w0, start = frame_grid(fr, lc.s[use], lc.t[use], (r, c))
    w, bmu = batch_som(pts[use], w0, iterations=iterations, local=True, start=start)
    return w, bmu, use, fr, fit


def supported_cells(
    ns: np.ndarray, nt: np.ndarray, outline: Any, *, spacing: float, reach_spacings: float = 3.0
) -> np.ndarray:
    """Which lattice squares lie over the leaf: (R-1, C-1) bool.

    A square counts when its centre, in the leaf's unrolled (s, t) coordinates, falls
    inside the leaf's outline triangulation (filled holes included) or within
    ``reach_spacings`` point spacings of a leaf point (the border squares reach past the
    last points to the true margin). Squares over empty space are not leaf: a lattice
    stretched over two leaves that segmentation left together (a V of diverging leaves)
    would otherwise count the gap between them, and project it onto the soil.
    """
    cs = 0.25 * (ns[:-1, :-1] + ns[:-1, 1:] + ns[1:, 1:] + ns[1:, :-1])
    ct = 0.25 * (nt[:-1, :-1] + nt[:-1, 1:] + nt[1:, 1:] + nt[1:, :-1])
    q = np.ascontiguousarray(np.c_[cs.ravel(), ct.ravel()])
    st = np.ascontiguousarray(outline.st, dtype=float)
    tri = np.ascontiguousarray(outline.triangles, dtype=np.int64)
    if len(st) < 3:
        return np.ones(cs.shape, dtype=bool)
    return _supported(st, tri, q, float(reach_spacings * spacing)).reshape(cs.shape)


@numba.njit(cache=True, nogil=True)
def _supported(
    st: np.ndarray, tri: np.ndarray, q: np.ndarray, reach: float
) -> np.ndarray:  # pragma: no cover - compiled
    """Whether each query point is within ``reach`` of a point of ``st`` or inside one of the triangles.

    The near test on a grid of cells at least half the reach wide (three cells around each point
    are searched); the triangle test only over the triangles
    wider than the reach (a point inside a triangle is no farther from its nearest corner than the
    circumradius ``e1 e2 e3 / (4 area)``), as numpy evaluated it.
    """
    n, m = st.shape[0], q.shape[0]
    x0, y0 = st[0, 0], st[0, 1]
    x1, y1 = x0, y0
    for i in range(n):
        x0, x1 = min(x0, st[i, 0]), max(x1, st[i, 0])
        y0, y1 = min(y0, st[i, 1]), max(y1, st[i, 1])
    cell = reach if reach > 0 else 1.0
    nx = min(int((x1 - x0) / cell) + 1, 4096)
    ny = min(int((y1 - y0) / cell) + 1, 4096)
    cx, cy = (x1 - x0) / nx + 1e-300, (y1 - y0) / ny + 1e-300
    count = np.zeros(nx * ny + 1, np.int64)
    cid = np.empty(n, np.int64)
    for i in range(n):
        c = min(int((st[i, 0] - x0) / cx), nx - 1) * ny + min(int((st[i, 1] - y0) / cy), ny - 1)
        cid[i] = c
        count[c + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    fill = count[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    ok = np.zeros(m, np.bool_)
    for j in range(m):
        px, py = q[j, 0], q[j, 1]
        ga, gb = int(np.floor((px - x0) / cx)), int(np.floor((py - y0) / cy))
        for a in range(max(ga - 3, 0), min(ga + 3, nx - 1) + 1):
            for b in range(max(gb - 3, 0), min(gb + 3, ny - 1) + 1):
                c = a * ny + b
                for r in range(count[c], count[c + 1]):
                    i = order[r]
                    dx, dy = st[i, 0] - px, st[i, 1] - py
                    if np.sqrt(dx * dx + dy * dy) <= reach:
                        ok[j] = True
                        break
                if ok[j]:
                    break
            if ok[j]:
                break
    rest = 0
    for j in range(m):
        if not ok[j]:
            rest += 1
    if rest == 0:
        return ok
    for t in range(tri.shape[0]):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        ax, ay = st[i1, 0] - st[i0, 0], st[i1, 1] - st[i0, 1]
        bx, by = st[i2, 0] - st[i1, 0], st[i2, 1] - st[i1, 1]
        ex, ey = st[i0, 0] - st[i2, 0], st[i0, 1] - st[i2, 1]
        e2 = (ax * ax + ay * ay) * (bx * bx + by * by) * (ex * ex + ey * ey)
        a4 = 2.0 * abs(ax * by - ay * bx)
        ra = reach * a4
        if not e2 > ra * ra:
            continue
        for j in range(m):
            if ok[j]:
                continue
            px, py = q[j, 0], q[j, 1]
            c1 = (st[i1, 0] - st[i0, 0]) * (py - st[i0, 1]) - (st[i1, 1] - st[i0, 1]) * (px - st[i0, 0])
            c2 = (st[i2, 0] - st[i1, 0]) * (py - st[i1, 1]) - (st[i2, 1] - st[i1, 1]) * (px - st[i1, 0])
            c3 = (st[i0, 0] - st[i2, 0]) * (py - st[i2, 1]) - (st[i0, 1] - st[i2, 1]) * (px - st[i2, 0])
            if (c1 >= 0 and c2 >= 0 and c3 >= 0) or (c1 <= 0 and c2 <= 0 and c3 <= 0):
                ok[j] = True
    return ok


def leaf_surface_area(
    points: np.ndarray,
    *,
    midrib: np.ndarray | None = None,
    shape: tuple[int, int] | None = None,
    iterations: int = 6,
    init: Literal["frame", "pca"] = "frame",
    border: bool = True,
    project: bool = True,
    deblur: bool = True,
    ruffles: bool = False,
    holes: Literal["fill", "keep"] = "fill",
    rng: np.random.Generator | int | None = 0,
    fit: LeafFit | None = None,
) -> LeafSurfaceResult:
    """One-sided area of a leaf: the outline's width over the fitted mid-surface, as a lattice triangle sum.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        The leaf's points (noise and floaters allowed).
    midrib : (M, 3) ndarray of float, optional
        Midrib polyline from the segmentation, base first.
    shape : (int, int), optional
        Lattice ``(R, C)``, rows along the midrib; default :func:`default_shape`.
    iterations : int
        Batch SOM epochs.
    init : {"frame", "pca"}
        ``"pca"`` is the plain SOM of the paper (and then ``border`` and
        ``project`` do not apply: its lattice area is returned as is).
    border : bool
        Move the border nodes to the data's border (fix 2).
    project : bool
        Put the nodes on the smooth mid-surface (fix 3).
    deblur : bool
        With ``border``: set the outline's mean width to the blur-deconvolved width
        (:func:`_deblur_offset`, fix 4).
    ruffles : bool
        With ``project``: add the area of the surface's waves about the smooth mid-surface
        (:func:`~laiflow.geometry.leaf.ruffle.ruffle_factors`, noise taken off, per lattice square; fix 5).
        Off by default: on ``tune`` it moved every perfect-label total up by 0.3-0.6 points (a
        family without ruffles) and the full flow's worst median leaf 6.9 -> 8.7 % (pieces of stem or
        of other leaves in a segment read as steep ruffles; docs/method.md, Ruffles).
    holes : {"fill", "keep"}
        Span interior gaps (missing texture) or subtract them (real holes).
    rng : numpy.random.Generator or int or None
        Seeds the leaf frame.
    fit : LeafFit, optional
        The leaf's frame fitted before (:func:`~laiflow.geometry.leaf.outline.fit_once`;
        ``midrib`` and ``rng`` are then not used); it also keeps the outline.

    Returns
    -------
    LeafSurfaceResult

    Examples
    --------
    3000 points spread evenly over a 50 x 8 cm blade (0.04 m2) that bends up along its length,
    measured with the three fixes and by the plain SOM of the paper:

    >>> gen = np.random.default_rng(0)
    >>> u = gen.random((3000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    >>> leaf = np.c_[u, 0.1 * u[:, 0] ** 2]
    >>> res = leaf_surface_area(leaf, rng=0)
    >>> round(res.area_m2, 3), res.lattice.shape
    (0.04, (39, 7, 3))
    >>> round(leaf_surface_area(leaf, init="pca", rng=0).area_m2, 3)
    0.025
    """
    pts = as_points(points)
    if holes not in ("fill", "keep"):
        raise UsageError(f"holes must be 'fill' or 'keep', got {holes!r}")
    w, bmu, use, fr, fit = _train(pts, shape=shape, iterations=iterations, init=init, midrib=midrib, rng=rng, fit=fit)
    r, c, _ = w.shape
    used = pts[use]
    diag: dict[str, Any] = {
        "shape": (r, c),
        "n_points": len(pts),
        "n_used": int(use.sum()),
        "area_som_m2": lattice_area(w),
        "quantisation_m": float(np.mean(np.linalg.norm(used - w.reshape(-1, 3)[bmu], axis=1))),
    }
    if fr is None:
        return LeafSurfaceResult(diag["area_som_m2"], w, diag)
    assert fit is not None  # _train returns a fit whenever it returns a frame
    diag.update(spacing_m=fr.spacing_m, thickness_m=fr.sigma_h_m)
    ns, nt, _ = fr.local(w.reshape(-1, 3))
    ns, nt = ns.reshape(r, c), nt.reshape(r, c)
    outline = fit.outline(holes=holes)
    if border:
        _border_fix(ns, nt, outline, fr.base_s, fr.tip_s)
        if deblur:
            lc = fit.coords
            off, sig = _deblur_offset(lc.s[use], lc.t[use], lc.h[use], fr, outline, lc.normal_noise_m)
            diag.update(deblur_offset_m=off, normal_noise_m=sig)
            _shrink(nt, off)
    w_border = w.copy()
    w_border[:, [0, -1]] = fr.to_world(ns[:, [0, -1]].ravel(), nt[:, [0, -1]].ravel()).reshape(r, 2, 3)
    w_border[[0, -1], :] = fr.to_world(ns[[0, -1], :].ravel(), nt[[0, -1], :].ravel()).reshape(2, c, 3)
    diag["area_border_m2"] = lattice_area(w_border)
    if project:
        nt = _respread(nt)
        final = fr.to_world(ns.ravel(), nt.ravel()).reshape(r, c, 3)
    else:
        final = w_border
    # Real holes (holes="keep") are subtracted below by their measured area, so the mask
    # uses the filled outline: it only drops squares over space beyond the leaf.
    cells = supported_cells(ns, nt, outline if holes == "fill" else fit.outline(holes="fill"), spacing=fr.spacing_m)
    diag["n_unsupported_cells"] = int((~cells).sum())
    diag["cells"] = cells
    if project and ruffles:
        lc = fit.coords
        su, tu = lc.s[use], lc.t[use]
        f = cell_factors(ns, nt, su, tu, ruffle_factors(su, tu, lc.h[use]))
        sheet = cell_areas(final)
        diag["area_sheet_m2"] = float(sheet[cells].sum())
        diag["ruffle_factor"] = float((sheet * f)[cells].sum() / max(diag["area_sheet_m2"], 1e-300))
        area = float((sheet * f)[cells].sum())
    else:
        area = lattice_area(final, cells)
    hole = outline.hole_area_m2 if holes == "keep" else 0.0
    area -= hole
    diag["hole_area_m2"] = hole
    logger.debug("SOM leaf area %.6g m2 (lattice %dx%d, %d points)", area, r, c, len(used))
    return LeafSurfaceResult(float(area), final, diag)
