"""Flattened-Delaunay leaf area: unroll the leaf, triangulate, map back.

The leaf's points are unrolled into their leaf coordinates ``(s, t)``
(:mod:`laiflow.geometry.leaf.fit`: arc length along the midrib, and across
measured along the surface), triangulated in 2-D (Delaunay:
:func:`laiflow.geometry._core.delaunay2d.delaunay`, compiled, with qhull where a
test is too close to call; the same triangles), and the triangles whose
circumradius exceeds ``alpha`` (default 6 in-surface point spacings) are
dropped (the alpha-shape criterion of Edelsbrunner et al. 1983: it carves
concave margins and tips out of the convex hull). Each kept triangle is mapped back onto the
leaf frame's smooth mid-surface (``h = 0``, so thickness noise adds no area)
and the area is the sum of the 3-D triangle areas.

Why 3-D areas: the unrolling preserves area exactly for developable blades
(bent along the midrib, V-folded: ``t`` is measured along the surface) but
not for twisted or sideways-curved ones, where ``ds`` stretches with ``t``;
the 3-D sum is right in both cases (``area_2d_m2`` is reported too).

Boundary correction (the half-cell rule): each sample stands for about one
cell of area ``1 / density``; the triangulation covers only half the cell
of every boundary vertex, so the triangle sum misses a strip half a cell
wide all round the outline. The estimator adds, for every boundary vertex, a
third of the area of its incident triangles (the half it is missing, at its
own local density); measured in ``docs/method.md`` (Leaf area, Flattened Delaunay).

Holes: a group of dropped triangles that does not reach the convex hull is an
enclosed gap. By default (``holes="fill"``) it is taken as missing texture,
the usual cause of holes in multi-view-stereo leaves, and filled. With
``holes="keep"``, gaps larger than an alpha disc are real holes (insect
damage, hail) and their polygon (through the rim points) is left out,
without a half-cell correction: on a hole the inward gap of the rim points
and the outward cut of the chords cancel, while on the convex outer margin
they add up. Smaller gaps are sampling gaps and are filled.

References
----------
.. [1] H. Edelsbrunner, D. G. Kirkpatrick and R. Seidel, "On the shape of a set of points
   in the plane," *IEEE Trans. Information Theory*, vol. 29, no. 4, pp. 551-559, 1983.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numba
import numpy as np
from scipy.spatial import Delaunay

from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.checks import as_points
from laiflow.geometry._core.delaunay2d import delaunay
from laiflow.geometry.leaf.fit import fit_leaf
from laiflow.geometry.leaf.margins import MarginBlur, margin_blur
from laiflow.geometry.leaf.model import LeafCoords, LeafFrame

__all__ = ["FlattenResult", "LeafFit", "Outline", "fit_once", "flattened_area", "leaf_outline", "outline_edges"]

logger = logging.getLogger(__name__)

#: Default alpha (largest kept circumradius) in in-surface point spacings.
ALPHA_SPACINGS = 6.0
#: Length of the bands along the midrib on which the margin blur is measured, in spacings.
BLUR_BAND_SPACINGS = 4.0
#: The blur of an outline on which none was measured.
_NO_BLUR = MarginBlur(0.0, float("nan"), 0, 0.0)


@dataclass(frozen=True)
class Outline:
    """The flattened triangulation of one leaf.

    Attributes
    ----------
    st : (n, 2) ndarray of float, metres
        Leaf coordinates of the triangulated points.
    triangles : (T, 3) ndarray of int
        Kept triangles (indices into ``st``), filled holes included, real holes not.
    area_m2 : float
        Corrected area: triangle sum plus the half cells of the boundary
        (on the 3-D surface when a frame was given).
    area_2d_m2 : float
        The same in the unrolled plane.
    triangle_area_m2 : float
        Plain sum of the kept triangles.
    hole_area_m2 : float
        Area of the real holes left out (``holes="keep"``).
    filled_m2 : float
        Area of the gaps filled.
    boundary : (E, 2) ndarray of int
        Outer boundary edges (holes filled).
    gap_m : float
        Mean distance from the outer boundary polyline to the true margin
        (outer half-cell area over the outer perimeter).
    vertex_gap_m : (n,) ndarray of float
        The same locally, at each outer boundary vertex: its half cell over
        half the length of its two boundary edges (0 off the boundary).
    blur : MarginBlur
        Measured blur of the margins; ``blur.offset_m`` is added outward to
        the gap-corrected boundary by :func:`outline_edges` and, times the
        outer perimeter, to ``area_m2`` and ``area_2d_m2``.
    """

    st: np.ndarray
    triangles: np.ndarray
    area_m2: float
    area_2d_m2: float
    triangle_area_m2: float
    hole_area_m2: float
    filled_m2: float
    boundary: np.ndarray
    gap_m: float
    vertex_gap_m: np.ndarray
    blur: MarginBlur = _NO_BLUR


@dataclass(frozen=True)
class FlattenResult:
    """Area of one leaf by the flattened-Delaunay estimator.

    Attributes
    ----------
    area_m2 : float
        Half-cell-corrected 3-D area of the kept triangles.
    area_2d_m2 : float
        The same in the unrolled plane.
    outline : Outline
    diagnostics : dict
        ``n_points``, ``n_used``, ``spacing_m``, ``alpha_m``, ``n_triangles``,
        ``triangle_area_m2`` (uncorrected), ``hole_area_m2``, ``filled_m2``.
    """

    area_m2: float
    area_2d_m2: float
    outline: Outline
    diagnostics: dict[str, Any] = field(default_factory=dict)


def _edges_of(tri: np.ndarray, nb: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Edges of triangles in ``inside`` whose neighbour across is not in it."""
    out = []
    for k in range(3):
        other = nb[:, k]
        border = inside & ((other < 0) | ~inside[np.maximum(other, 0)])
        out.append(tri[border][:, [(k + 1) % 3, (k + 2) % 3]])
    return np.concatenate(out)


def leaf_outline(
    s: np.ndarray,
    t: np.ndarray,
    *,
    spacing: float,
    alpha: float | None = None,
    holes: Literal["fill", "keep"] = "fill",
    frame: LeafFrame | None = None,
    surface: np.ndarray | None = None,
) -> Outline:
    """Alpha-shape triangulation of a leaf in its unrolled coordinates.

    Parameters
    ----------
    s, t : (n,) ndarray of float, metres
        Leaf coordinates of the leaf's (inlier) points.
    spacing : float
        In-surface point spacing, metres.
    alpha : float, optional
        Largest kept circumradius, metres (default :data:`ALPHA_SPACINGS` x spacing).
    holes : {"fill", "keep"}
        See the module docstring.
    frame : LeafFrame, optional
        When given, areas are measured on its smooth 3-D surface, else in the plane.
    surface : (n, 3) ndarray of float, optional
        The points on that surface (``frame.to_world(s, t)``) when known, as
        :class:`~laiflow.geometry.leaf.model.LeafCoords` keeps them.

    Returns
    -------
    Outline
    """
    if holes not in ("fill", "keep"):
        raise UsageError(f"holes must be 'fill' or 'keep', got {holes!r}")
    st = np.column_stack([np.asarray(s, float), np.asarray(t, float)])
    if len(st) < 3 or spacing <= 0:
        raise InputError(f"a leaf outline needs at least 3 spread points, got {len(st)}; pass a larger leaf")
    a_max = ALPHA_SPACINGS * spacing if alpha is None else float(alpha)
    tn = delaunay(st)  # compiled Bowyer-Watson; qhull where it cannot decide
    if tn is None:
        dt = Delaunay(st)
        tn = dt.simplices, dt.neighbors
    tri, nb = tn
    a2, keep = triangle_shapes(st, np.ascontiguousarray(tri, dtype=np.int64), 4.0 * a_max)  # circumradius <= alpha
    if frame is None:
        area = a2
    else:
        xyz = frame.to_world(st[:, 0], st[:, 1]) if surface is None else np.asarray(surface, dtype=np.float64)
        area = surface_areas(np.ascontiguousarray(xyz), np.ascontiguousarray(tri, dtype=np.int64))
    # groups of dropped triangles; those touching the hull are outside the leaf
    comp, outer = dropped_groups(np.ascontiguousarray(nb, dtype=np.int64), keep)
    drop = np.flatnonzero(~keep)
    comp = comp[drop]
    enclosed = np.zeros(len(tri), bool)
    enclosed[drop] = ~outer[comp]
    real = np.zeros(len(tri), bool)
    if holes == "keep" and enclosed.any():
        size = np.bincount(comp, a2[drop], minlength=len(outer))
        real[drop] = enclosed[drop] & (size[comp] > np.pi * a_max**2)
    filled = keep | enclosed
    final = filled & ~real
    boundary = _edges_of(tri, nb, filled)

    ff = tri[filled]
    rim = np.unique(boundary)

    def measure(ar: np.ndarray) -> tuple[float, float, float, float, np.ndarray]:
        inc = np.bincount(ff.ravel(), np.repeat(ar[filled] / 3.0, 3), minlength=len(st))
        outer_half = float(inc[rim].sum()) if len(boundary) else 0.0  # the half cells of the rim
        hole = float(ar[real].sum())
        tri_sum = float(ar[filled].sum()) - hole
        return tri_sum + outer_half, tri_sum, hole, outer_half, inc

    corrected, tri_sum, hole, outer_half, inc = measure(area)
    flat = measure(a2)[0] if frame is not None else corrected
    elen = np.linalg.norm(st[boundary[:, 0]] - st[boundary[:, 1]], axis=1)
    perim = float(elen.sum())
    gap = outer_half / perim if perim > 0 else 0.0
    share = np.bincount(boundary.ravel(), np.repeat(0.5 * elen, 2), minlength=len(st))
    vgap = np.where(share > 0, inc / np.maximum(share, 1e-300), 0.0)
    ol = Outline(
        st, tri[final], corrected, flat, tri_sum, hole, float(area[enclosed & ~real].sum()), boundary, gap, vgap
    )
    # blur of the margins, measured on bands BLUR_BAND_SPACINGS spacings long
    ds = BLUR_BAND_SPACINGS * spacing
    bands = np.arange(st[:, 0].min() + 0.5 * ds, st[:, 0].max(), ds)
    if len(bands) < 2:
        return ol
    bl = margin_blur(st[:, 0], st[:, 1], bands, *_gap_edges(ol, bands), spacing=spacing)
    perim_3d = (
        perim if frame is None else float(np.linalg.norm(xyz[boundary[:, 0]] - xyz[boundary[:, 1]], axis=1).sum())
    )
    return replace(ol, area_m2=corrected + bl.offset_m * perim_3d, area_2d_m2=flat + bl.offset_m * perim, blur=bl)


def _gap_edges(outline: Outline, s_query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`outline_edges` without the blur offset."""
    q = np.ascontiguousarray(s_query, dtype=np.float64).ravel()
    return cut_boundary(outline.st, np.ascontiguousarray(outline.boundary, dtype=np.int64), outline.vertex_gap_m, q)


@numba.njit(cache=True, nogil=True)
def triangle_shapes(
    st: np.ndarray, tri: np.ndarray, four_alpha: float
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Plane area of every triangle and whether its circumradius (``e1 e2 e3 / (4 area)``) is within alpha."""
    n = tri.shape[0]
    a2 = np.empty(n)
    keep = np.empty(n, np.bool_)
    for i in range(n):
        x0, y0 = st[tri[i, 0], 0], st[tri[i, 0], 1]
        x1, y1 = st[tri[i, 1], 0], st[tri[i, 1], 1]
        x2, y2 = st[tri[i, 2], 0], st[tri[i, 2], 1]
        dx, dy = x1 - x2, y1 - y2
        e0 = np.sqrt(dx * dx + dy * dy)
        dx, dy = x2 - x0, y2 - y0
        e1 = np.sqrt(dx * dx + dy * dy)
        dx, dy = x0 - x1, y0 - y1
        e2 = np.sqrt(dx * dx + dy * dy)
        d1x, d1y, d2x, d2y = x1 - x0, y1 - y0, x2 - x0, y2 - y0
        a = 0.5 * abs(d1x * d2y - d1y * d2x)
        a2[i] = a
        keep[i] = e0 * e1 * e2 <= four_alpha * max(a, 1e-300)
    return a2, keep


@numba.njit(cache=True, nogil=True)
def surface_areas(xyz: np.ndarray, tri: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """lattice.triangle_areas(xyz[tri]): half the norm of the cross product of two edges, as numpy computes it."""
    out = np.empty(tri.shape[0])
    for i in range(tri.shape[0]):
        a, b, c = tri[i, 0], tri[i, 1], tri[i, 2]
        u0, u1, u2 = xyz[b, 0] - xyz[a, 0], xyz[b, 1] - xyz[a, 1], xyz[b, 2] - xyz[a, 2]
        v0, v1, v2 = xyz[c, 0] - xyz[a, 0], xyz[c, 1] - xyz[a, 1], xyz[c, 2] - xyz[a, 2]
        c0, c1, c2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        out[i] = 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    return out


@numba.njit(cache=True, nogil=True)
def dropped_groups(nb: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Groups of dropped triangles joined across their edges: group of every triangle (-1 when kept), and
    whether each group touches the convex hull (a missing neighbour)."""
    n = keep.shape[0]
    comp = np.full(n, -1, np.int64)
    outer = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    count = 0
    for i in range(n):
        if keep[i] or comp[i] >= 0:
            continue
        comp[i] = count
        stack[0] = i
        top = 1
        hull = False
        while top > 0:
            top -= 1
            j = stack[top]
            for k in range(3):
                o = nb[j, k]
                if o < 0:
                    hull = True
                elif not keep[o] and comp[o] < 0:
                    comp[o] = count
                    stack[top] = o
                    top += 1
        outer[count] = hull
        count += 1
    return comp, outer[:count].copy()


@numba.njit(cache=True, nogil=True)
def cut_boundary(
    st: np.ndarray, boundary: np.ndarray, vgap: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Leftmost and rightmost cut of the boundary edges by each line ``s = q``, pushed out by the local gap.

    NaN where the line cuts no edge.
    """
    m = q.shape[0]
    left = np.empty(m)
    right = np.empty(m)
    for c in range(m):
        lo_v, hi_v = np.inf, -np.inf
        lo_x, hi_x = 0.0, 0.0
        hit = False
        for e in range(boundary.shape[0]):
            ia, ib = boundary[e, 0], boundary[e, 1]
            sa, sb = st[ia, 0], st[ib, 0]
            lo, hi = min(sa, sb), max(sa, sb)
            if not (lo <= q[c] and q[c] < hi):
                continue
            f = (q[c] - sa) / (sb - sa if hi > lo else 1.0)
            tq = st[ia, 1] + f * (st[ib, 1] - st[ia, 1])
            gq = vgap[ia] + f * (vgap[ib] - vgap[ia])
            hit = True
            if tq < lo_v:
                lo_v, lo_x = tq, tq - gq
            if tq > hi_v:
                hi_v, hi_x = tq, tq + gq
        left[c] = lo_x if hit else np.nan
        right[c] = hi_x if hit else np.nan
    return left, right


def outline_edges(outline: Outline, s_query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right margin of the outline at arc lengths ``s_query``.

    The outer boundary polyline is cut by each line ``s = const`` and the
    extreme cuts are pushed outward by the local boundary gap (interpolated
    between the edge's two vertices) and by the measured blur offset
    (``outline.blur.offset_m``, negative when the points are blurred past the
    margin), so they stand for the true margin (NaN where the line misses the leaf).

    Parameters
    ----------
    outline : Outline
    s_query : (m,) ndarray of float, metres

    Returns
    -------
    left, right : (m,) ndarray of float, metres
    """
    left, right = _gap_edges(outline, s_query)
    return left - outline.blur.offset_m, right + outline.blur.offset_m


@dataclass(frozen=True)
class LeafFit:
    """One leaf's fitted frame, its points' coordinates and outlines, fitted once and shared.

    :func:`~laiflow.geometry.area.som.leaf_surface_area`,
    :func:`flattened_area` and :func:`~laiflow.geometry.leaf.traits.leaf_traits`
    take it as ``fit=`` so the paper flow fits each leaf's frame (and its
    default outline) once instead of once per estimator; the answers are
    those of a fresh fit with the same ``midrib`` and ``rng``.

    Attributes
    ----------
    frame : LeafFrame
    coords : LeafCoords
        Coordinates of the ``n_points`` points the frame was fitted to.
    """

    frame: LeafFrame
    coords: LeafCoords
    _outlines: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_points(self) -> int:
        """Points the frame was fitted to."""
        return len(self.coords.s)

    def outline(self, *, alpha: float | None = None, holes: Literal["fill", "keep"] = "fill") -> Outline:
        """:func:`leaf_outline` of the inlier points on the frame's surface (computed once per ``alpha, holes``)."""
        key = (None if alpha is None else float(alpha), holes)
        if key not in self._outlines:
            lc, use = self.coords, self.coords.inlier
            self._outlines[key] = leaf_outline(
                lc.s[use],
                lc.t[use],
                spacing=self.frame.spacing_m,
                alpha=alpha,
                holes=holes,
                frame=self.frame,
                surface=None if lc.surface is None else lc.surface[use],
            )
        return self._outlines[key]

    def check(self, n_points: int) -> LeafFit:
        """Itself, after checking it was fitted to ``n_points`` points."""
        if self.n_points != n_points:
            raise UsageError(
                f"the leaf fit is for {self.n_points} points, not {n_points}; "
                "pass the points it was fitted to or fit=None"
            )
        return self


def fit_once(
    points: np.ndarray,
    *,
    midrib: np.ndarray | None = None,
    rng: np.random.Generator | int | None = 0,
    per_knot: float | None = None,
) -> LeafFit:
    """Fit the leaf frame of one leaf (:func:`~laiflow.geometry.leaf.fit.fit_leaf`) for sharing.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
    midrib : (M, 3) ndarray of float, optional
        Midrib polyline, base first.
    rng : numpy.random.Generator or int or None
    per_knot : float or None
        Points per knot interval the frame's surface is fitted on (None, the default: every
        working-set point; :data:`~laiflow.geometry.leaf.fit.FIT_POINTS_PER_KNOT`: the subset).

    Returns
    -------
    LeafFit

    Examples
    --------
    >>> gen = np.random.default_rng(0)
    >>> u = gen.random((3000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    >>> fit = fit_once(np.c_[u, 0.1 * u[:, 0] ** 2], rng=0)
    >>> fit.n_points, round(fit.outline().area_m2, 4)
    (3000, 0.04)
    """
    return LeafFit(*fit_leaf(as_points(points), midrib=midrib, rng=rng, per_knot=per_knot))


def flattened_area(
    points: np.ndarray,
    *,
    midrib: np.ndarray | None = None,
    alpha: float | None = None,
    holes: Literal["fill", "keep"] = "fill",
    rng: np.random.Generator | int | None = 0,
    fit: LeafFit | None = None,
) -> FlattenResult:
    """One-sided leaf area by the flattened Delaunay triangulation.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        The leaf's points (thickness noise and floaters allowed).
    midrib : (M, 3) ndarray of float, optional
        Midrib polyline from the segmentation, base first.
    alpha : float, optional
        Largest kept circumradius in the unrolled plane, metres (default
        :data:`ALPHA_SPACINGS` in-surface spacings).
    holes : {"fill", "keep"}
        Fill enclosed gaps (missing texture) or keep real holes out.
    rng : numpy.random.Generator or int or None
        Seeds the leaf frame.
    fit : LeafFit, optional
        The leaf's frame fitted before (:func:`fit_once`; ``midrib`` and ``rng`` are then not used).

    Returns
    -------
    FlattenResult

    Examples
    --------
    3000 points spread evenly over a 50 x 8 cm blade (0.04 m2) that bends up along its length:

    >>> gen = np.random.default_rng(0)
    >>> u = gen.random((3000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    >>> leaf = np.c_[u, 0.1 * u[:, 0] ** 2]
    >>> round(flattened_area(leaf, rng=0).area_m2, 4)
    0.04
    """
    pts = as_points(points)
    if holes not in ("fill", "keep"):
        raise UsageError(f"holes must be 'fill' or 'keep', got {holes!r}")
    fit = fit_once(pts, midrib=midrib, rng=rng) if fit is None else fit.check(len(pts))
    fr, lc = fit.frame, fit.coords
    use = lc.inlier
    ol = fit.outline(alpha=alpha, holes=holes)
    diag = {
        "n_points": len(pts),
        "n_used": int(use.sum()),
        "spacing_m": fr.spacing_m,
        "alpha_m": ALPHA_SPACINGS * fr.spacing_m if alpha is None else float(alpha),
        "n_triangles": len(ol.triangles),
        "triangle_area_m2": ol.triangle_area_m2,
        "hole_area_m2": ol.hole_area_m2,
        "filled_m2": ol.filled_m2,
    }
    logger.debug("flattened leaf area %.6g m2 (%d triangles)", ol.area_m2, len(ol.triangles))
    return FlattenResult(ol.area_m2, ol.area_2d_m2, ol, diag)
