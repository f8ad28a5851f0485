"""The leaf frame as a data model: the fitted midrib, its moving frame and profile, and point coordinates.

:class:`LeafFrame` holds a fitted frame (midrib spline, across and normal
directions per knot, the cross-section profile) and maps points to and from
leaf coordinates ``(s, t, h)`` (:meth:`LeafFrame.local`,
:meth:`LeafFrame.to_world`); :class:`LeafCoords` holds the coordinates of a
leaf's points. The fit itself is :func:`laiflow.geometry.leaf.fit.fit_leaf`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import TYPE_CHECKING, ClassVar

import numba
import numpy as np
from scipy.interpolate import CubicSpline

from laiflow.geometry.leaf.kernels import (
    arc_from,
    arc_terms,
    curve_at,
    curve_distance,
    foot_at,
    frame_at,
    nearest_vertex,
    newton_step,
    refine_projection,
    surface_at,
)
from laiflow.geometry.leaf.working_set import slab_inliers

__all__ = ["LeafCoords", "LeafFrame", "unit_rows"]

logger = logging.getLogger(__name__)


def partition_quantile(x: np.ndarray, q: float | list[float]) -> np.ndarray:
    """``np.quantile(x, q)`` (linear method, bit for bit) by a compiled selection, cheaper on leaf-sized samples.

    NaN if ``x`` holds one, as in numpy; ``q`` a float or a list of floats in [0, 1]. The order
    statistics are the sample's whatever the selection, and the interpolation is numpy's; only
    where ``-0.0`` and ``0.0`` both fall on a quantile's place may its zero take the other sign
    (numpy's own pick between equal values). 30 -> 13 us on 3,200 values (one ``q``).
    """
    a = np.array(x, dtype=np.float64).ravel()
    qs = np.asarray(q, dtype=np.float64)
    if a.size == 0 or qs.ndim > 1:
        return np.quantile(a, qs)
    out = _quantiles(a, np.ascontiguousarray(qs.ravel()))
    return out[0] if qs.ndim == 0 else out


@numba.njit(cache=True, nogil=True)
def _quantiles(a: np.ndarray, qs: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """:func:`partition_quantile` of a non-empty ``a`` (reordered in place) at every ``qs``."""
    n = a.shape[0]
    out = np.empty(qs.shape[0])
    for i in range(n):
        if a[i] != a[i]:
            out[:] = np.nan
            return out
    # the positions needed, ascending: each is selected within the part right of the last one
    pos = np.empty(2 * qs.shape[0], np.int64)
    for j in range(qs.shape[0]):
        v = (n - 1) * qs[j]
        lo = math.floor(v)
        top = v >= n - 1
        pos[2 * j] = n - 1 if top else lo
        pos[2 * j + 1] = n - 1 if top else lo + 1
    order = np.sort(pos)
    start = 0
    for j in range(order.shape[0]):
        _select(a, start, n - 1, order[j])
        start = order[j]
    for j in range(qs.shape[0]):
        v = (n - 1) * qs[j]
        gamma = v - math.floor(v)
        prev, nxt = a[pos[2 * j]], a[pos[2 * j + 1]]
        diff = nxt - prev
        out[j] = nxt - diff * (1 - gamma) if gamma >= 0.5 else prev + diff * gamma
    return out


@numba.njit(cache=True, nogil=True)
def _select(a: np.ndarray, lo: int, hi: int, k: int) -> None:  # pragma: no cover - compiled
    """Reorder ``a[lo:hi + 1]`` so that ``a[k]`` is its order statistic, no larger value left of it and no
    smaller right of it (quickselect, median-of-three pivots; a sort when it stalls)."""
    rounds = 0
    while hi > lo:
        rounds += 1
        if rounds > 64:
            a[lo : hi + 1] = np.sort(a[lo : hi + 1])
            return
        mid = (lo + hi) // 2
        x, y, z = a[lo], a[mid], a[hi]
        piv = max(min(x, y), min(max(x, y), z))
        i, j = lo, hi
        while i <= j:
            while a[i] < piv:
                i += 1
            while a[j] > piv:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


def unit_rows(v: np.ndarray) -> np.ndarray:
    """``v`` (..., 3) scaled to unit length along its last axis (zero rows stay zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def hat_weights(x: np.ndarray, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the left knot and weight of the right one (linear interpolation, clamped)."""
    if len(knots) == 1:
        return np.zeros(len(x), int), np.zeros(len(x))
    step = knots[1] - knots[0]
    f = np.clip((x - knots[0]) / step, 0.0, len(knots) - 1 - 1e-12)
    i = np.floor(f).astype(int)
    return i, f - i


def _arc(b: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """Arc length of the profile from 0 to ``b`` (closed form, slope is linear per side; numpy's ``arcsinh``)."""
    alpha, beta, x = arc_terms(b, coef)
    return arc_from(b, alpha, beta, x, np.arcsinh(x), np.arcsinh(alpha))


@lru_cache(maxsize=64)
def _spline_tables(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Values and slopes (per knot step) of the natural cubic spline through ``k`` equally
    spaced knots at 16 points per step, as ``(16 (k - 1) + 1, k)`` matrices on the knot values."""
    sp = CubicSpline(np.arange(k, dtype=float), np.eye(k), bc_type="natural")
    u = np.linspace(0.0, k - 1.0, 16 * (k - 1) + 1)
    val, der = sp(u), sp(u, 1)
    val.flags.writeable = der.flags.writeable = False
    return val, der


@dataclass(frozen=True)
class LeafCoords:
    """Per-point leaf coordinates (metres): ``s`` along, ``t`` across along the surface,
    ``h`` off the surface, and ``inlier``: on the local slab and not isolated in
    ``(s, t)``, see :func:`slab_inliers` (floaters that land on the slab off the
    margin fail; so do the last few points of a very sparse pointed tip). From
    :func:`fit_leaf`, points left out of a dense leaf's working set have NaN
    ``s, t, h`` and are not inliers. ``surface``, (n, 3) or None: each point's
    foot on the smooth blade (``LeafFrame.to_world(s, t)``, to float rounding),
    kept by :func:`fit_leaf` so the outline does not solve for it again. ``normal_noise_m``,
    float or None: the inliers' :func:`~laiflow.geometry.leaf.blur.normal_noise`, which
    :func:`fit_leaf` measures on the kNN table of its slab test (None: not measured)."""

    s: np.ndarray
    t: np.ndarray
    h: np.ndarray
    inlier: np.ndarray
    surface: np.ndarray | None = None
    normal_noise_m: float | None = None


@dataclass(frozen=True)
class LeafFrame:
    """Smooth midrib, moving frame and cross-section profile of one leaf.

    Attributes
    ----------
    s_knots : (K,) ndarray of float, metres
        Equally spaced arc lengths of the frame knots (may extend past the data).
    centre, across, normal : (K, 3) ndarray of float
        Midrib point, unit across direction and unit normal at each knot.
    s_profile : (P,) ndarray of float
        Knots of the profile coefficients.
    profile : (P, 5) ndarray of float
        Coefficients of ``g(b)`` at each profile knot.
    base_s, tip_s : float
        Robust data extent along the midrib (base and tip), metres.
    spacing_m : float
        In-surface point spacing (median nearest-neighbour distance in ``(s, t)``).
    sigma_h_m : float
        Robust standard deviation of ``h`` (blade thickness noise).
    """

    s_knots: np.ndarray
    centre: np.ndarray
    across: np.ndarray
    normal: np.ndarray
    s_profile: np.ndarray
    profile: np.ndarray
    base_s: float
    tip_s: float
    spacing_m: float
    sigma_h_m: float
    if TYPE_CHECKING:  # pragma: no cover
        # Dense tables set per instance in __post_init__ (not dataclass fields);
        # ClassVar only keeps the type checker from treating them as fields.
        _ds: ClassVar[np.ndarray]
        _dc: ClassVar[np.ndarray]
        _dt: ClassVar[np.ndarray]

    @property
    def length_m(self) -> float:
        """Midrib length from base to tip, metres."""
        return float(self.tip_s - self.base_s)

    def __post_init__(self) -> None:
        # Dense table of the natural cubic spline through the knots: every
        # later evaluation is a cheap linear interpolation in it.
        k = len(self.s_knots)
        ds = np.linspace(self.s_knots[0], self.s_knots[-1], 16 * (k - 1) + 1)
        step = np.diff(self.s_knots)
        if k >= 3 and bool(
            np.all(np.abs(step - step[0]) <= 1e-9 * np.abs(step[0]))
        ):  # np.allclose(step, step[0], rtol=1e-9, atol=0)
            val, der = _spline_tables(k)  # equal knot steps (every fitted frame): two small products
            dc, dt = val @ self.centre, der @ self.centre
        else:
            sp = CubicSpline(self.s_knots, self.centre, bc_type="natural")
            dc, dt = sp(ds), sp(ds, 1)
        object.__setattr__(self, "_ds", ds)
        object.__setattr__(self, "_dc", dc)
        object.__setattr__(self, "_dt", unit_rows(dt))

    def _like(self, **changes: object) -> LeafFrame:
        """This frame with fields other than the midrib (``s_knots``, ``centre``) changed, its dense tables reused."""
        fr = object.__new__(LeafFrame)
        for f in fields(LeafFrame):
            object.__setattr__(fr, f.name, changes.pop(f.name, getattr(self, f.name)))
        if changes:
            raise TypeError(f"not a LeafFrame field or the midrib: {sorted(changes)}")
        for a in ("_ds", "_dc", "_dt"):
            object.__setattr__(fr, a, getattr(self, a))
        return fr

    def midrib(self, s: np.ndarray | None = None) -> np.ndarray:
        """(M, 3) midrib points at arc lengths ``s`` (default: 64 from base to tip)."""
        s = np.linspace(self.base_s, self.tip_s, 64) if s is None else np.asarray(s, float)
        return self._curve(s)[0]

    def _tables(self) -> tuple[np.ndarray, ...]:
        """The dense midrib table and the frame's knots, contiguous float64, for the compiled loops."""
        kt = self.__dict__.get("_kt")
        if kt is None:
            kt = tuple(
                np.ascontiguousarray(a, dtype=np.float64)
                for a in (self._ds, self._dc, self._dt, self.s_knots, self.across, self.s_profile, self.profile)
            )
            object.__setattr__(self, "_kt", kt)
        return kt

    def _curve(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Midrib point and unit tangent at every ``s`` (straight beyond the knots)."""
        return curve_at(np.ascontiguousarray(s, dtype=np.float64), *self._tables()[:3])

    def _distance(self, points: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Distance of every point to the midrib point at its ``s``, (N,) metres."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        return curve_distance(pts, np.ascontiguousarray(s, dtype=np.float64), *self._tables()[:3])

    def _frame(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Midrib point, tangent, across, normal and profile coefficients at every ``s``."""
        return frame_at(np.ascontiguousarray(s, dtype=np.float64), *self._tables())

    def project(self, points: np.ndarray) -> np.ndarray:
        """Arc length ``s`` of the foot of each point on the midrib, (N,) metres.

        Beyond the ends the midrib continues straight, so ``s`` may be
        negative or exceed the last knot.
        """
        pts = np.ascontiguousarray(points, dtype=np.float64)
        ds, dc, dt = self._tables()[:3]
        # the nearest point of the dense table, then the foot on the polyline segment on the side the point lies
        return refine_projection(pts, nearest_vertex(pts, dc), ds, dc, dt)

    def coords(self, points: np.ndarray) -> LeafCoords:
        """``(s, t, h)`` of every point, see :class:`LeafCoords`.

        Parameters
        ----------
        points : (N, 3) ndarray of float, metres
        """
        s, t, h = self.local(points)
        return LeafCoords(s, t, h, slab_inliers(s, t, h, spacing=self.spacing_m, sigma_h=self.sigma_h_m))

    def local(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(s, t, h)`` of every point ((N,) each, metres), without the inlier test."""
        pts = np.asarray(points, float)
        return self._local_at(pts, self.project(pts))

    def _local_at(self, pts: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`local` of ``pts`` whose midrib arc lengths ``s`` are known (a projection on this midrib)."""
        return self._local_feet(pts, s)[:3]

    def _local_feet(self, pts: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_local_at` and each point's foot on the smooth blade (:meth:`to_world` of its ``(s, t)``:
        the foot's across coordinate is the one to_world's Newton solve finds, to float rounding)."""
        c, _, B, N, coef = self._frame(s)
        bf, h = foot_at(np.ascontiguousarray(pts, dtype=np.float64), c, B, N, coef)
        return s, _arc(bf, coef), h, surface_at(c, B, N, coef, bf, h, False)

    def to_world(self, s: np.ndarray, t: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """Points of the smooth blade at leaf coordinates ``(s, t)`` (offset ``h``).

        Parameters
        ----------
        s, t : (M,) ndarray of float, metres
        h : (M,) ndarray of float, optional
            Height off the surface (default 0: on the surface).

        Returns
        -------
        (M, 3) ndarray of float, metres
        """
        s, t = np.asarray(s, float).ravel(), np.asarray(t, float).ravel()
        hh = np.zeros(1) if h is None else np.asarray(h, float).ravel()
        s, t, hh = (np.ascontiguousarray(a) for a in np.broadcast_arrays(s, t, hh))
        c, _, B, N, coef = self._frame(s)
        b = t.copy()
        tol = 1e-13 * (1.0 + (float(np.abs(t).max()) if t.size else 0.0))
        for _ in range(5):  # Newton on the profile's arc length (converged in 1-3 steps)
            alpha, beta, x = arc_terms(b, coef)
            if newton_step(b, t, alpha, beta, x, np.arcsinh(x), np.arcsinh(alpha), tol):
                break
        return surface_at(c, B, N, coef, b, hh, h is not None)
