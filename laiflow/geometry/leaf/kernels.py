"""Compiled point loops of :class:`~laiflow.geometry.leaf.model.LeafFrame` (numba).

Every evaluation of a leaf frame (midrib point and tangent at ``s``, the
moving frame and the profile coefficients, a point's ``(s, t, h)``, the
surface point at ``(s, t)``) is a handful of arithmetic operations per point
on small tables. In numpy each operation is a pass over the points and a
temporary array, and a leaf asks for about twenty such evaluations (a few
hundred lattice nodes or a few thousand points each), so the fixed cost of
the calls dominated. These loops do the same arithmetic, in the same order
(sums of three terms left to right, as numpy reduces a short last axis; no
fast-math, so no fused multiply-adds), and give the numpy expressions'
results bit for bit (the tests compare them).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "across_moments",
    "arc_from",
    "arc_terms",
    "curve_at",
    "curve_distance",
    "foot_at",
    "frame_at",
    "nearest_vertex",
    "newton_step",
    "profile_offsets",
    "refine_projection",
    "surface_at",
]


@numba.njit(cache=True, nogil=True)
def _hat1(x: float, k0: float, step: float, nk: int) -> tuple[int, float]:  # pragma: no cover - compiled
    """model.hat_weights for one value (NaN stays NaN, at knot 0)."""
    if nk == 1:
        return 0, 0.0
    f = (x - k0) / step
    top = (nk - 1) - 1e-12
    if f < 0.0:
        f = 0.0
    elif f > top:
        f = top
    if f != f:
        return 0, f
    i = math.floor(f)
    return i, f - i


@numba.njit(cache=True, nogil=True)
def _lerp_row(values: np.ndarray, i: int, w: float, out: np.ndarray, p: int) -> None:  # pragma: no cover - compiled
    """Linear interpolation between rows ``i`` and ``i + 1`` of ``values`` (weight ``w``) into ``out[p]``."""
    if values.shape[0] == 1:
        for d in range(values.shape[1]):
            out[p, d] = values[0, d]
        return
    a = 1 - w
    for d in range(values.shape[1]):
        out[p, d] = values[i, d] * a + values[i + 1, d] * w


@numba.njit(cache=True, nogil=True)
def _unit_row(v: np.ndarray, p: int) -> None:  # pragma: no cover - compiled
    """model.unit_rows of row ``p`` in place."""
    n = math.sqrt(v[p, 0] * v[p, 0] + v[p, 1] * v[p, 1] + v[p, 2] * v[p, 2])
    if n < 1e-300:
        n = 1e-300
    v[p, 0] = v[p, 0] / n
    v[p, 1] = v[p, 1] / n
    v[p, 2] = v[p, 2] / n


@numba.njit(cache=True, nogil=True)
def curve_at(
    s: np.ndarray, ds: np.ndarray, dc: np.ndarray, dt: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """LeafFrame._curve: midrib point and unit tangent at every ``s`` (straight beyond the table)."""
    n = s.shape[0]
    c = np.empty((n, 3))
    T = np.empty((n, 3))
    step = ds[1] - ds[0]
    nk = ds.shape[0]
    lo, hi = ds[0], ds[nk - 1]
    for p in range(n):
        i, w = _hat1(s[p], lo, step, nk)
        _lerp_row(dc, i, w, c, p)
        _lerp_row(dt, i, w, T, p)
        _unit_row(T, p)
        sc = s[p]
        if sc < lo:
            sc = lo
        elif sc > hi:
            sc = hi
        if s[p] != sc:
            e = s[p] - sc
            for d in range(3):
                c[p, d] = c[p, d] + e * T[p, d]
    return c, T


@numba.njit(cache=True, nogil=True)
def curve_distance(
    pts: np.ndarray, s: np.ndarray, ds: np.ndarray, dc: np.ndarray, dt: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """``np.linalg.norm(pts - curve_at(s, ds, dc, dt)[0], axis=1)``: each point's distance to its midrib point."""
    c, _ = curve_at(s, ds, dc, dt)
    out = np.empty(s.shape[0])
    for p in range(s.shape[0]):
        dx, dy, dz = pts[p, 0] - c[p, 0], pts[p, 1] - c[p, 1], pts[p, 2] - c[p, 2]
        out[p] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return out


@numba.njit(cache=True, nogil=True)
def frame_at(
    s: np.ndarray,
    ds: np.ndarray,
    dc: np.ndarray,
    dt: np.ndarray,
    s_knots: np.ndarray,
    across: np.ndarray,
    s_profile: np.ndarray,
    profile: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """LeafFrame._frame: midrib point, tangent, across, normal and profile coefficients at every ``s``."""
    n = s.shape[0]
    c, T = curve_at(s, ds, dc, dt)
    B = np.empty((n, 3))
    N = np.empty((n, 3))
    coef = np.empty((n, profile.shape[1]))
    nk, np_ = s_knots.shape[0], s_profile.shape[0]
    kstep = s_knots[1] - s_knots[0] if nk > 1 else 1.0
    pstep = s_profile[1] - s_profile[0] if np_ > 1 else 1.0
    for p in range(n):
        i, w = _hat1(s[p], s_knots[0], kstep, nk)
        _lerp_row(across, i, w, B, p)
        dot = B[p, 0] * T[p, 0] + B[p, 1] * T[p, 1] + B[p, 2] * T[p, 2]
        for d in range(3):
            B[p, d] = B[p, d] - dot * T[p, d]
        _unit_row(B, p)
        N[p, 0] = T[p, 1] * B[p, 2] - T[p, 2] * B[p, 1]
        N[p, 1] = T[p, 2] * B[p, 0] - T[p, 0] * B[p, 2]
        N[p, 2] = T[p, 0] * B[p, 1] - T[p, 1] * B[p, 0]
        j, v = _hat1(s[p], s_profile[0], pstep, np_)
        _lerp_row(profile, j, v, coef, p)
    return c, T, B, N, coef


@numba.njit(cache=True, nogil=True)
def arc_terms(
    b: np.ndarray, coef: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The slope terms of model._arc at every ``b``: ``alpha``, ``beta`` and ``alpha + beta b``
    (the arguments of the two ``arcsinh`` that :func:`arc_from` needs, taken by numpy's own ``arcsinh``,
    which differs from the C library's in the last bit)."""
    n = b.shape[0]
    alpha = np.empty(n)
    beta = np.empty(n)
    x = np.empty(n)
    for p in range(n):
        sg = -1.0 if b[p] < 0 else 1.0
        alpha[p] = coef[p, 1] + sg * coef[p, 2]
        beta[p] = 2.0 * (coef[p, 3] + sg * coef[p, 4])
        x[p] = alpha[p] + beta[p] * b[p]
    return alpha, beta, x


@numba.njit(cache=True, nogil=True)
def _arc1(
    b: float, alpha: float, beta: float, x: float, ash_x: float, ash_alpha: float
) -> float:  # pragma: no cover - compiled
    """Arc length of the profile from 0 to ``b`` (closed form), given the two ``arcsinh``."""
    if abs(beta * b) < 1e-6:
        m = alpha + 0.5 * beta * b
        return b * math.sqrt(1 + m * m)
    f1 = 0.5 * (x * math.sqrt(1 + x * x) + ash_x)
    f0 = 0.5 * (alpha * math.sqrt(1 + alpha * alpha) + ash_alpha)
    return (f1 - f0) / beta


@numba.njit(cache=True, nogil=True)
def arc_from(
    b: np.ndarray, alpha: np.ndarray, beta: np.ndarray, x: np.ndarray, ash_x: np.ndarray, ash_alpha: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """Arc length of the profile from 0 to every ``b``.

    From :func:`arc_terms` and numpy's ``arcsinh`` of its ``x`` and ``alpha``.
    """
    out = np.empty(b.shape[0])
    for p in range(b.shape[0]):
        out[p] = _arc1(b[p], alpha[p], beta[p], x[p], ash_x[p], ash_alpha[p])
    return out


@numba.njit(cache=True, nogil=True)
def _g1(b: float, coef: np.ndarray, p: int) -> float:  # pragma: no cover - compiled
    """The profile ``g(b)`` of ``coef[p]``: ``(1, b, |b|, b^2, b |b|) . coef[p]``, summed left to right as numpy."""
    ab = abs(b)
    return (((1.0 * coef[p, 0] + b * coef[p, 1]) + ab * coef[p, 2]) + (b * b) * coef[p, 3]) + (b * ab) * coef[p, 4]


@numba.njit(cache=True, nogil=True)
def foot_at(
    pts: np.ndarray, c: np.ndarray, B: np.ndarray, N: np.ndarray, coef: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The foot (:func:`_foot1`) of every point in the frame ``c, B, N, coef`` at its ``s``.

    Returns the across coordinate ``b`` of the foot and the height ``h`` of every point.
    """
    n = pts.shape[0]
    bf = np.empty(n)
    h = np.empty(n)
    for p in range(n):
        r0, r1, r2 = pts[p, 0] - c[p, 0], pts[p, 1] - c[p, 1], pts[p, 2] - c[p, 2]
        b = r0 * B[p, 0] + r1 * B[p, 1] + r2 * B[p, 2]
        nn = r0 * N[p, 0] + r1 * N[p, 1] + r2 * N[p, 2]
        bf[p], h[p] = _foot1(b, nn, coef, p)
    return bf, h


@numba.njit(cache=True, nogil=True)
def _foot1(b: float, nn: float, coef: np.ndarray, p: int) -> tuple[float, float]:  # pragma: no cover - compiled
    """The foot of one ``(b, n)`` on the profile ``coef[p]`` (one Gauss-Newton step): its ``b``, the signed distance."""
    ab = abs(b)
    g = _g1(b, coef, p)
    sgn = 0.0 if b == 0 else (1.0 if b > 0 else (-1.0 if b < 0 else b))
    dg = ((coef[p, 1] + coef[p, 2] * sgn) + 2 * coef[p, 3] * b) + 2 * coef[p, 4] * ab
    q = 1.0 + dg * dg
    return b + (nn - g) * dg / q, (nn - g) / math.sqrt(q)


@numba.njit(cache=True, nogil=True)
def newton_step(
    b: np.ndarray,
    t: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    x: np.ndarray,
    ash_x: np.ndarray,
    ash_alpha: np.ndarray,
    tol: float,
) -> bool:  # pragma: no cover - compiled
    """One Newton step on the arc length for every point (``b`` in place), unless the largest residual is within ``tol``
    (then True and ``b`` untouched: every point takes the same number of steps)."""
    n = b.shape[0]
    res = np.empty(n)
    worst = 0.0
    for p in range(n):
        res[p] = _arc1(b[p], alpha[p], beta[p], x[p], ash_x[p], ash_alpha[p]) - t[p]
        a = abs(res[p])
        if a > worst or a != a:
            worst = a
    if n == 0 or worst <= tol:
        return True
    for p in range(n):
        b[p] = b[p] - res[p] / math.sqrt(1 + x[p] * x[p])
    return False


@numba.njit(cache=True, nogil=True)
def surface_at(
    c: np.ndarray, B: np.ndarray, N: np.ndarray, coef: np.ndarray, b: np.ndarray, h: np.ndarray, use_h: bool
) -> np.ndarray:  # pragma: no cover - compiled
    """``c + b B + (g(b) + h) N`` of every point (``h`` only when ``use_h``)."""
    n = b.shape[0]
    out = np.empty((n, 3))
    for p in range(n):
        g = _g1(b[p], coef, p)
        if use_h:
            g = g + h[p]
        for d in range(3):
            out[p, d] = (c[p, d] + b[p] * B[p, d]) + g * N[p, d]
    return out


@numba.njit(cache=True, nogil=True)
def refine_projection(
    pts: np.ndarray, j: np.ndarray, ds: np.ndarray, dc: np.ndarray, dt: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """LeafFrame.project after the nearest table point ``j``: the foot in the moving frame's normal plane.

    Along a table segment ``[lo, lo + 1]`` the midrib point is ``c(u) = dc[lo] + u e`` and the
    tangent the interpolated ``T(u) = dt[lo] + u (dt[lo + 1] - dt[lo])`` (the frame's own, up to
    its length), so the foot solves ``(p - c(u)) . T(u) = 0``, a quadratic in ``u`` (solved by
    Newton steps from its linear part). Its ``s`` is the one :meth:`LeafFrame.to_world` put the
    point at, and it is continuous: a foot on the polyline would give every point in the wedge
    outside a table vertex that vertex's ``s`` (equal ``s`` values, exactly collinear points of
    the unrolled leaf). Beyond the table the midrib continues straight; a point past the
    curvature centre (where the normal planes cross) takes the foot on the segment.
    """
    n = pts.shape[0]
    m = ds.shape[0]
    h = ds[1] - ds[0]
    out = np.empty(n)
    for p in range(n):
        k = j[p]
        px, py, pz = pts[p, 0], pts[p, 1], pts[p, 2]
        fk = (px - dc[k, 0]) * dt[k, 0] + (py - dc[k, 1]) * dt[k, 1] + (pz - dc[k, 2]) * dt[k, 2]
        lo = k - 1 if fk < 0 else k
        step = 0  # the direction the walk has taken (a foot past the segment's end is on the next one)
        while True:
            if lo < 0 or lo > m - 2:  # on the straight continuation
                e = 0 if lo < 0 else m - 1
                out[p] = ds[e] + ((px - dc[e, 0]) * dt[e, 0] + (py - dc[e, 1]) * dt[e, 1] + (pz - dc[e, 2]) * dt[e, 2])
                break
            u = _segment_foot(px, py, pz, dc, dt, lo)
            if u > 1.0 and step >= 0:
                lo += 1
                step = 1
                continue
            if u < 0.0 and step <= 0:
                lo -= 1
                step = -1
                continue
            if u < 0.0:
                u = 0.0
            elif u > 1.0:
                u = 1.0
            out[p] = ds[lo] + u * h
            break
    return out


@numba.njit(cache=True, nogil=True)
def _segment_foot(
    px: float, py: float, pz: float, dc: np.ndarray, dt: np.ndarray, lo: int
) -> float:  # pragma: no cover - compiled
    """``u`` of the foot of ``p`` on table segment ``lo`` (see :func:`refine_projection`; not clamped)."""
    r0, r1, r2 = px - dc[lo, 0], py - dc[lo, 1], pz - dc[lo, 2]
    e0, e1, e2 = dc[lo + 1, 0] - dc[lo, 0], dc[lo + 1, 1] - dc[lo, 1], dc[lo + 1, 2] - dc[lo, 2]
    t0, t1, t2 = dt[lo, 0], dt[lo, 1], dt[lo, 2]
    d0, d1, d2 = dt[lo + 1, 0] - t0, dt[lo + 1, 1] - t1, dt[lo + 1, 2] - t2
    a = r0 * t0 + r1 * t1 + r2 * t2
    b = (r0 * d0 + r1 * d1 + r2 * d2) - (e0 * t0 + e1 * t1 + e2 * t2)
    c = -(e0 * d0 + e1 * d1 + e2 * d2)
    if b < 0:
        u = -a / b
        for _ in range(3):
            fp = b + 2.0 * c * u
            if fp >= 0:
                break
            u = u - (a + (b + c * u) * u) / fp
        return u
    # past the curvature centre (the normal planes cross): the foot on the segment
    den = e0 * e0 + e1 * e1 + e2 * e2
    if den < 1e-300:
        den = 1e-300
    return (r0 * e0 + r1 * e1 + r2 * e2) / den


@numba.njit(cache=True, nogil=True)
def nearest_vertex(pts: np.ndarray, dc: np.ndarray, block: int = 16) -> np.ndarray:  # pragma: no cover - compiled
    """Index of the nearest row of ``dc`` (the dense midrib table, a smooth polyline) to every point.

    Exact, as a cKDTree query (up to points at exactly equal distances): the table is cut into runs of
    ``block`` rows, each bounded by a sphere; a run is searched only when its sphere may hold a row
    nearer than the best so far, starting with the run whose centre is nearest.
    """
    m = dc.shape[0]
    nb = (m + block - 1) // block
    cen = np.empty((nb, 3))
    rad = np.empty(nb)
    for b in range(nb):
        lo, hi = b * block, min((b + 1) * block, m)
        for d in range(3):
            cen[b, d] = 0.5 * (dc[lo, d] + dc[hi - 1, d])
        r = 0.0
        for k in range(lo, hi):
            dx, dy, dz = dc[k, 0] - cen[b, 0], dc[k, 1] - cen[b, 1], dc[k, 2] - cen[b, 2]
            r = max(r, math.sqrt(dx * dx + dy * dy + dz * dz))
        rad[b] = r * (1.0 + 1e-9) + 1e-300
    out = np.empty(pts.shape[0], np.int64)
    cd2 = np.empty(nb)
    for p in range(pts.shape[0]):
        px, py, pz = pts[p, 0], pts[p, 1], pts[p, 2]
        first = 0
        for b in range(nb):
            dx, dy, dz = px - cen[b, 0], py - cen[b, 1], pz - cen[b, 2]
            cd2[b] = dx * dx + dy * dy + dz * dz
            if cd2[b] < cd2[first]:
                first = b
        best = np.inf
        reach = np.inf  # sqrt(best): a run whose sphere lies wholly beyond it holds no nearer row
        arg = 0
        for it in range(nb + 1):
            b = first if it == 0 else it - 1
            if it > 0:
                if b == first:
                    continue
                lim = rad[b] + reach
                if cd2[b] > lim * lim:  # the centre farther than radius + best distance (no square root)
                    continue
            improved = False
            for k in range(b * block, min((b + 1) * block, m)):
                dx, dy, dz = dc[k, 0] - px, dc[k, 1] - py, dc[k, 2] - pz
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best or (d2 == best and k < arg):
                    best = d2
                    arg = k
                    improved = True
            if improved:
                reach = math.sqrt(best)
        out[p] = arg
    return out


@numba.njit(cache=True, nogil=True)
def profile_normal_equations(
    bf: np.ndarray, w: np.ndarray, j: np.ndarray, wgt: np.ndarray, rhs: np.ndarray, n_prof: int
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Weighted normal equations ``A^T W A``, ``A^T W rhs`` of the cross-section profile fit.

    Row ``p`` of ``A`` is ``[phi (1 - w), phi w]`` at columns ``5 j .. 5 j + 9``, with ``phi`` the
    profile basis ``(1, b, |b|, b^2, b |b|)`` at ``bf[p]``: the profile coefficients are
    interpolated linearly between stations ``j`` and ``j + 1``. Returns the ``5 n_prof + 5``
    square system (the last five rows, past the last station, are left for the caller to drop).
    Points of weight 0 add nothing.
    """
    size = 5 * n_prof + 5
    AtA = np.zeros((size, size))
    Atb = np.zeros(size)
    phi = np.empty(10)
    for p in range(bf.shape[0]):
        g = wgt[p]
        if g == 0.0:
            continue
        b = bf[p]
        ab = abs(b)
        a, c = 1.0 - w[p], w[p]
        phi[0], phi[1], phi[2], phi[3], phi[4] = a, b * a, ab * a, b * b * a, b * ab * a
        phi[5], phi[6], phi[7], phi[8], phi[9] = c, b * c, ab * c, b * b * c, b * ab * c
        o = 5 * j[p]
        for r in range(10):
            wr = phi[r] * g
            Atb[o + r] += wr * rhs[p]
            for s in range(r, 10):
                AtA[o + r, o + s] += wr * phi[s]
    for r in range(size):
        for s in range(r):
            AtA[r, s] = AtA[s, r]
    return AtA, Atb


@numba.njit(cache=True, nogil=True)
def profile_foot(
    b: np.ndarray, n: np.ndarray, cf: np.ndarray, j: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The foot (:func:`_foot1`) of every ``(b, n)`` on the profile interpolated between stations ``j`` and ``j + 1``
    (coefficients ``cf[j] (1 - w) + cf[j + 1] w``, the last station held): the foot's ``b`` and the
    signed distance to it."""
    m = b.shape[0]
    last = cf.shape[0] - 1
    cpt = np.empty((m, cf.shape[1]))
    bo = np.empty(m)
    res = np.empty(m)
    for p in range(m):
        i0 = j[p]
        i1 = i0 + 1 if i0 < last else last
        a, c = 1.0 - w[p], w[p]
        for d in range(cf.shape[1]):
            cpt[p, d] = cf[i0, d] * a + cf[i1, d] * c
        bo[p], res[p] = _foot1(b[p], n[p], cpt, p)
    return bo, res


@numba.njit(cache=True, nogil=True)
def across_moments(
    pts: np.ndarray, c: np.ndarray, T: np.ndarray, s: np.ndarray, core: np.ndarray, s_knots: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """The second moments ``r r^T`` of the core points' offsets from their midrib point ``c`` across the
    tangent ``T``, summed per nearest knot: (K, 3, 3), as the fit's numpy expressions summed them
    (``r -= (r . T) T``; the knot ``i`` or ``i + 1`` of :func:`model.hat_weights` by its weight; a
    ``numpy.bincount`` per entry, in row order)."""
    k = s_knots.shape[0]
    step = s_knots[1] - s_knots[0] if k > 1 else 1.0
    cov = np.zeros((k, 3, 3))
    for p in range(pts.shape[0]):
        if not core[p]:
            continue
        r0, r1, r2 = pts[p, 0] - c[p, 0], pts[p, 1] - c[p, 1], pts[p, 2] - c[p, 2]
        dot = r0 * T[p, 0] + r1 * T[p, 1] + r2 * T[p, 2]
        r0, r1, r2 = r0 - dot * T[p, 0], r1 - dot * T[p, 1], r2 - dot * T[p, 2]
        i, w = _hat1(s[p], s_knots[0], step, k)
        j = i if w < 0.5 else i + 1
        cov[j, 0, 0] += r0 * r0
        cov[j, 0, 1] += r0 * r1
        cov[j, 0, 2] += r0 * r2
        cov[j, 1, 1] += r1 * r1
        cov[j, 1, 2] += r1 * r2
        cov[j, 2, 2] += r2 * r2
    for j in range(k):
        cov[j, 1, 0], cov[j, 2, 0], cov[j, 2, 1] = cov[j, 0, 1], cov[j, 0, 2], cov[j, 1, 2]
    return cov


@numba.njit(cache=True, nogil=True)
def profile_offsets(
    pts: np.ndarray, c: np.ndarray, B: np.ndarray, N: np.ndarray, s: np.ndarray, s_profile: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Every point's offset from its midrib point along the across and normal directions (``b``, ``n``),
    and its left profile station and the right one's weight (:func:`model.hat_weights` on ``s_profile``)."""
    m = pts.shape[0]
    b = np.empty(m)
    n = np.empty(m)
    j = np.empty(m, np.int64)
    w = np.empty(m)
    nk = s_profile.shape[0]
    step = s_profile[1] - s_profile[0] if nk > 1 else 1.0
    for p in range(m):
        r0, r1, r2 = pts[p, 0] - c[p, 0], pts[p, 1] - c[p, 1], pts[p, 2] - c[p, 2]
        b[p] = r0 * B[p, 0] + r1 * B[p, 1] + r2 * B[p, 2]
        n[p] = r0 * N[p, 0] + r1 * N[p, 1] + r2 * N[p, 2]
        j[p], w[p] = _hat1(s[p], s_profile[0], step, nk)
    return b, n, j, w
