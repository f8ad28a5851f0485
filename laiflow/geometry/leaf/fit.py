"""A leaf's own frame: midrib-following coordinates ``(s, t, h)``.

One leaf (its points, and optionally the midrib polyline found by the
segmentation) gets

* a smooth principal curve (the midrib) from base to tip, parametrised by arc
  length ``s``;
* a moving frame along it: tangent ``T(s)``, across direction ``B(s)`` (in the
  blade) and normal ``N(s) = T x B``;
* a smooth cross-section profile: the blade is ``X(s, b) = c(s) + b B(s) +
  g(s, b) N(s)`` with ``g(s, b) = c0 + c1 b + c2 |b| + c3 b^2 + c4 b |b|``
  (tilt, V fold, curl), coefficients piecewise linear in ``s``;

and every point its coordinates: ``s`` (arc length along the midrib), ``t``
(signed distance across the blade *measured along the surface*, the arc
length of the profile from the midrib) and ``h`` (height off the surface: the
thickness noise of multi-view-stereo clouds). Leaf area, the SOM
initialisation and the traits all work in these coordinates, so the noise
never enters an area: surfaces are rebuilt with ``h = 0`` (:meth:`LeafFrame.to_world`).

Midrib without a hint: a geodesic ordering (graph shortest paths from one
extreme to the other, so hairpin-drooping leaves cannot fold) seeds a
principal-curve iteration (bin by ``s``, centroids, re-project). The base is
the end with more points in its last 15 % of length (maize blades taper to a
point at the tip); pass ``midrib`` (base first) to fix it.

The outline estimators shared by the SOM border fix, the flattened area and
the traits (:func:`~laiflow.geometry.leaf.margins.robust_end`,
:func:`~laiflow.geometry.leaf.margins.band_edges`, the margin blur) live in
:mod:`laiflow.geometry.leaf.margins`; the frame and coordinate classes in
:mod:`laiflow.geometry.leaf.model`; the working set and the slab test in
:mod:`laiflow.geometry.leaf.working_set`.

Dense leaves: :func:`fit_leaf` measures a leaf on its working set
(:func:`~laiflow.geometry.leaf.working_set.working_set`: at most about
:data:`~laiflow.geometry.leaf.working_set.LEAF_POINTS` distinct locations, a uniform
random thinning), so its cost stops growing with the density.

The midrib is a principal curve (Hastie & Stuetzle 1989) started from a geodesic
ordering, smoothed by a Whittaker smoother (Whittaker 1923; Eilers 2003).

References
----------
.. [1] T. Hastie and W. Stuetzle, "Principal curves," *Journal of the American
   Statistical Association*, vol. 84, no. 406, pp. 502-516, 1989.
.. [2] E. T. Whittaker, "On a new method of graduation," *Proceedings of the Edinburgh
   Mathematical Society*, vol. 41, pp. 63-75, 1923.
.. [3] P. H. C. Eilers, "A perfect smoother," *Analytical Chemistry*, vol. 75, no. 14,
   pp. 3631-3636, 2003.
"""

from __future__ import annotations

import logging
from typing import cast

import numba
import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from laiflow.errors import InputError, UsageError
from laiflow.geometry._core.checks import as_points
from laiflow.geometry._core.graph import geodesic_from, graph_components
from laiflow.geometry._core.thinning import workers_for
from laiflow.geometry.leaf.blur import normal_noise_in
from laiflow.geometry.leaf.kernels import across_moments, profile_foot, profile_normal_equations, profile_offsets
from laiflow.geometry.leaf.margins import robust_end
from laiflow.geometry.leaf.model import LeafCoords, LeafFrame, partition_quantile, unit_rows
from laiflow.geometry.leaf.working_set import LEAF_POINTS, even_subset, spacing_slab_table, working_set

__all__ = ["FIT_POINTS_PER_KNOT", "fit_leaf", "leaf_frame"]

logger = logging.getLogger(__name__)

_Z = np.array([0.0, 0.0, 1.0])

#: Ridge weight (relative to the along-``s`` smoothing penalty, both times the fit's own scale
#: ``1e-2 trace / n``) pulling the cross-section's curvature terms (``b^2``, ``b|b|``) toward a
#: straight V fold: fitted freely they followed the noise on narrow blades (+50 % area). The value
#: was chosen on today's generator (the ``tune`` family: truth-labelled exp1-6 leaves, seeds 0-4,
#: docs/method.md, Leaf area).
CURL_SHRINK = 1e2

#: Points per knot interval of the midrib that the frame's smooth surface is fitted on. The frame
#: resolves the leaf into ``k`` knot intervals along (``k`` = working-set points / 120, 8-28) and
#: a five-term cross-section profile across, so a few dozen points per interval fix it (each
#: interval's centroid, across direction and profile terms) as well as the 120 do: a larger
#: working set is fitted on an even subset of this many per interval (:func:`even_subset`) and
#: every working-set point then gets its coordinates on that frame. The value was chosen on the
#: ``tune`` family (perfect labels, docs/method.md, Leaf area, Frame fit subset).
FIT_POINTS_PER_KNOT = 40


def _initial_order(pts: np.ndarray, gen: np.random.Generator) -> np.ndarray:
    """Geodesic distance from one extreme of the leaf, per point (NaN if unreachable)."""
    m = min(len(pts), 500)
    sub = pts[np.sort(gen.choice(len(pts), m, replace=False))] if len(pts) > m else pts
    tree = cKDTree(sub)
    # the 8-NN graph capped at 3 gaps (graph.neighbourhood_graph's, on one thread: a
    # leaf-sized query costs less than starting the threads)
    dist, idx = tree.query(sub, k=min(9, m), workers=1)
    gap = float(np.median(dist[:, min(3, m - 1)]))
    ok = dist[:, 1:] <= 3.0 * gap
    rows = np.repeat(np.arange(m), dist.shape[1] - 1).reshape(ok.shape)[ok]
    g = sparse.coo_matrix((np.maximum(dist[:, 1:][ok], 3e-9 * gap), (rows, idx[:, 1:][ok])), shape=(m, m)).tocsr()
    graph = g.maximum(g.T).tocsr()
    _, lab = graph_components(graph)
    big = np.flatnonzero(lab == np.bincount(lab).argmax())
    d0, _ = geodesic_from(graph, big[:1])
    a = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
    d, _ = geodesic_from(graph, np.array([a]))
    _, nn = tree.query(pts, workers=workers_for(len(pts)))
    return d[nn]


@numba.njit(cache=True, nogil=True)
def _bin_sums(
    u: np.ndarray, edges: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Count and coordinate sums of the points in each bin ``clip(searchsorted(edges, u) - 1, 0, k - 1)``
    (``k = len(edges) - 1``), summed in row order as ``numpy.bincount`` sums them."""
    k = edges.shape[0] - 1
    cnt = np.zeros(k)
    cen = np.zeros((k, 3))
    for p in range(u.shape[0]):
        i = min(max(np.searchsorted(edges, u[p]) - 1, 0), k - 1)
        cnt[i] += 1.0
        for d in range(3):
            cen[i, d] += points[p, d]
    return cnt, cen


def _knots_from(
    points: np.ndarray,
    u: np.ndarray,
    k: int,
    *,
    stiffness: float = 2.0,
    lims: tuple[float, float] | None = None,
) -> np.ndarray:
    """Centroids of ``k`` equal bins of ``u``, smoothed by a discrete smoothing spline.

    The bins span the 0.5 and 99.5 % quantiles of ``u`` (``lims`` when the caller has them).

    The Whittaker smoother (weights = bin counts, normalised to mean 1)
    penalises third differences with ``stiffness ** 6`` (a smoothing window
    of ``stiffness`` knots that barely shrinks a circular arc) and second
    differences with ``0.16 stiffness ** 4`` (a window of ``0.6 stiffness``
    knots, so wide blades such as discs get straight midribs). It keeps the curve from
    hooking toward a corner at the ends, the classic principal-curve end
    bias. :func:`leaf_frame` sets ``stiffness`` to the half width in knots:
    the midrib does not bend more sharply than the blade is wide, where the
    ``(s, t)`` chart would fold, and a circular droop is shrunk by < 0.01 %.
    """
    lo, hi = partition_quantile(u, [0.005, 0.995]) if lims is None else lims
    edges = np.linspace(lo, hi, k + 1)
    cnt, cen = _bin_sums(
        np.ascontiguousarray(u, dtype=np.float64), edges, np.ascontiguousarray(points, dtype=np.float64)
    )
    ok = cnt > 0
    cen, w = cen[ok] / cnt[ok, None], cnt[ok] / cnt[ok].mean()
    if len(cen) < 5:
        return cen
    D2 = np.diff(np.eye(len(cen)), 2, axis=0)
    D3 = np.diff(D2, 1, axis=0)
    pen = 0.16 * stiffness**4 * D2.T @ D2 + stiffness**6 * D3.T @ D3
    return np.linalg.solve(np.diag(w) + pen, w[:, None] * cen)


def _resample(poly: np.ndarray, k: int, extend: float) -> tuple[np.ndarray, np.ndarray]:
    """``k`` points equally spaced along a polyline extended straight by ``extend`` at both ends."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-12])
    poly = poly[keep]
    if len(poly) < 2:
        raise InputError("the leaf has no extent along its midrib; pass a leaf with distinct points")
    t0, t1 = unit_rows(poly[1] - poly[0]), unit_rows(poly[-1] - poly[-2])
    poly = np.concatenate([[poly[0] - extend * t0], poly, [poly[-1] + extend * t1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    s = np.linspace(0.0, arc[-1], k)
    knots = np.stack([np.interp(s, arc, poly[:, d]) for d in range(3)], 1)
    return s - extend, knots


def leaf_frame(
    points: np.ndarray,
    *,
    midrib: np.ndarray | None = None,
    n_knots: int | None = None,
    iterations: int = 2,
    max_points: int | None = LEAF_POINTS,
    rng: np.random.Generator | int | None = 0,
    per_knot: float | None = None,
) -> LeafFrame:
    """Fit the leaf frame of one leaf; see :func:`fit_leaf` (which also returns the coordinates)."""
    return fit_leaf(
        points, midrib=midrib, n_knots=n_knots, iterations=iterations, max_points=max_points, rng=rng, per_knot=per_knot
    )[0]


def fit_leaf(
    points: np.ndarray,
    *,
    midrib: np.ndarray | None = None,
    n_knots: int | None = None,
    iterations: int = 2,
    max_points: int | None = LEAF_POINTS,
    rng: np.random.Generator | int | None = 0,
    per_knot: float | None = None,
) -> tuple[LeafFrame, LeafCoords]:
    """Fit the leaf frame of one leaf, on its working set.

    A leaf with more than ``max_points`` distinct locations is measured on a
    uniform random thinning to about that many (:func:`working_set`): the
    frame is fitted to them, and only they get coordinates and can be
    inliers, so every estimator that shares the fit (SOM, flattened, traits)
    costs the same at any density.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        The leaf's points (floaters and thickness noise allowed).
    midrib : (M, 3) ndarray of float, optional
        Midrib polyline from the segmentation, base first; it seeds the
        principal curve and fixes which end is the base.
    n_knots : int, optional
        Knots along the midrib (default ``clip(N // 120, 8, 28)``).
    iterations : int
        Principal-curve refinements.
    max_points : int or None
        Budget of distinct locations of the working set (None: every point).
    rng : numpy.random.Generator or int or None
        Seeds the thinning and the subsample of the geodesic ordering.
    per_knot : float or None
        The frame's surface is fitted on an even subset of about this many working-set points
        per knot interval (:data:`FIT_POINTS_PER_KNOT` is the measured choice); None (the
        default) fits it on every working-set point.
        Either way every working-set point gets its coordinates and its inlier test.

    Returns
    -------
    frame : LeafFrame
    coords : LeafCoords
        The coordinates of all ``N`` points (``frame.coords(points)``) on the
        working set; points left out of it have NaN ``s, t, h`` and are not
        inliers (``frame.coords`` gives theirs).

    Examples
    --------
    3000 points spread evenly over a 50 x 8 cm blade that bends up along its length:

    >>> gen = np.random.default_rng(0)
    >>> u = gen.random((3000, 2)) * [0.5, 0.08] - [0.0, 0.04]
    >>> leaf = np.c_[u, 0.1 * u[:, 0] ** 2]
    >>> frame, coords = fit_leaf(leaf, rng=0)
    >>> round(frame.length_m, 2), round(frame.spacing_m, 4), bool(coords.inlier.mean() > 0.99)
    (0.5, 0.0017, True)
    """
    allpts = as_points(points)
    if len(allpts) < 12:
        raise InputError(f"a leaf needs at least 12 points for its frame, got {len(allpts)}; merge it or drop it")
    gen = np.random.default_rng(rng)
    work = working_set(allpts, max_points=max_points, rng=gen)
    pts = allpts[work] if len(work) < len(allpts) else allpts
    k = int(n_knots or np.clip(len(pts) // 120, 8, 28))
    if per_knot is not None and per_knot <= 0:
        raise UsageError(
            f"per_knot must be positive (points per knot interval), got {per_knot}; or None for every point"
        )
    budget = None if per_knot is None else max(round(per_knot * k), 12)
    if budget is None or budget >= len(pts):
        fr, lc = _fit_work(pts, midrib, k, iterations, gen)
    else:
        sub = even_subset(pts, budget, salt=int(gen.integers(0, 2**63)))
        fr, lc = _fit_work(pts, midrib, k, iterations, gen, sub=sub)
    if len(work) == len(allpts):
        return fr, lc
    s, t, h = (np.full(len(allpts), np.nan) for _ in range(3))
    inl = np.zeros(len(allpts), bool)
    surf = np.full((len(allpts), 3), np.nan)
    for a, b in zip((s, t, h, inl, surf), (lc.s, lc.t, lc.h, lc.inlier, lc.surface)):
        a[work] = b
    logger.debug("leaf frame on %d of %d points", len(work), len(allpts))
    return fr, LeafCoords(s, t, h, inl, surf, lc.normal_noise_m)


def _fit_work(
    allpts: np.ndarray,
    midrib: np.ndarray | None,
    k: int,
    iterations: int,
    gen: np.random.Generator,
    sub: np.ndarray | None = None,
) -> tuple[LeafFrame, LeafCoords]:
    """:func:`fit_leaf` on ``allpts`` with ``k`` knots; the surface fitted on the rows ``sub`` only when given."""
    pts = allpts if sub is None else allpts[sub]
    core = np.ones(len(pts), bool)
    if midrib is None:
        u = _initial_order(pts, gen)
        core = np.isfinite(u)
        poly = _knots_from(pts[core], u[core], k)
    else:
        poly = np.asarray(midrib, float).reshape(-1, 3)
    ext = 0.5 * np.linalg.norm(np.diff(poly, axis=0), axis=1).sum() / k
    s_kn, cen = _resample(poly, k, ext)
    zero = np.zeros((k, 3))
    for it in range(iterations + 1):
        fr = LeafFrame(s_kn, cen, zero, zero, np.zeros(1), np.zeros((1, 5)), 0.0, 1.0, 0.0, 0.0)
        s = fr.project(pts)
        dist = fr._distance(pts, s)
        core = dist <= 2.0 * partition_quantile(dist, 0.9)
        if it == iterations:
            break
        half_w = float(partition_quantile(dist[core], 0.95))
        s_lo, s_hi = partition_quantile(s[core], [0.005, 0.995])
        step = (s_hi - s_lo) / k
        poly = _knots_from(pts[core], s[core], k, stiffness=half_w / max(step, 1e-12), lims=(s_lo, s_hi))
        ext = 0.5 * (s_hi - s_lo) / k
        s_kn, cen = _resample(poly, k, ext)
    ends = np.array([robust_end(s[core], side=-1), robust_end(s[core], side=1)])
    if midrib is None:
        fifteen = 0.15 * (ends[1] - ends[0])
        n_lo = np.count_nonzero(core & (s < ends[0] + fifteen))
        n_hi = np.count_nonzero(core & (s > ends[1] - fifteen))
        if n_hi > n_lo:  # the base is the broader end
            s_kn, cen = -s_kn[::-1], cen[::-1]
            s, ends = -s, -ends[::-1]
    shift = ends[0]
    s_kn, s, ends = s_kn - shift, s - shift, ends - shift
    if sub is None:
        return _measure(_fit_surface(pts, s, core, s_kn, cen, ends), pts, core, s)
    fr = _fit_surface(pts, s, core, s_kn, cen, ends)
    # every point's arc length on the fitted midrib, and its core (near the midrib), as on the subset
    s = fr.project(allpts)
    dist = fr._distance(allpts, s)
    return _measure(fr, allpts, dist <= 2.0 * partition_quantile(dist, 0.9), s)


def _fit_surface(
    pts: np.ndarray, s: np.ndarray, core: np.ndarray, s_kn: np.ndarray, cen: np.ndarray, ends: np.ndarray
) -> LeafFrame:
    """Across directions per knot, then the robust cross-section profile (the frame before :func:`_measure`)."""
    k = len(s_kn)
    zero = np.zeros((k, 3))
    fr0 = fr = LeafFrame(
        s_kn, cen, zero, zero, np.zeros(1), np.zeros((1, 5)), *cast(tuple[float, float], ends), 0.0, 0.0
    )
    c, T = fr._curve(s)
    # the core points' offsets across the midrib, their second moments summed per nearest knot (compiled)
    cov = across_moments(np.ascontiguousarray(pts, dtype=np.float64), c, T, s, core, fr._tables()[3])
    pad = np.concatenate([cov[:1], cov, cov[-1:]])
    cov = 0.25 * pad[:-2] + 0.5 * pad[1:-1] + 0.25 * pad[2:]
    B = np.linalg.eigh(cov)[1][:, :, 2]
    for m in range(1, k):
        if B[m] @ B[m - 1] < 0:
            B[m] = -B[m]
    Tk = fr._curve(s_kn)[1]
    B = unit_rows(B - np.sum(B * Tk, axis=1, keepdims=True) * Tk)
    N = np.cross(Tk, B)
    if np.sum(N @ _Z) < 0:
        B, N = -B, -N
    n_prof = int(np.clip(k // 3, 2, 8))
    s_prof = np.linspace(ends[0], ends[1], n_prof)
    fr = fr0._like(across=B, normal=N, s_profile=s_prof, profile=np.zeros((n_prof, 5)))
    c, _, Bp, Np, _ = fr._frame(s)
    b, n, jj, ww = profile_offsets(np.ascontiguousarray(pts, dtype=np.float64), c, Bp, Np, s, fr._tables()[5])
    w0 = max(float(partition_quantile(np.abs(b[core]), 0.9)), 1e-12)
    # The normal equations assembled point by point in one compiled loop (block-tridiagonal:
    # each point touches the two stations around it); no large BLAS call, whose contended
    # threads cost more than the fit.
    jj = np.ascontiguousarray(jj, dtype=np.int64)
    bo = b / w0
    rhs = n / w0
    # smooth along s (first and second differences) and shrink the curvature
    # terms (b^2, b|b|, nearly collinear with |b|) toward a straight V
    D1 = np.diff(np.eye(n_prof), 1, axis=0)
    D2 = np.diff(np.eye(n_prof), 2, axis=0)
    reg = np.kron(D1.T @ D1 + D2.T @ D2, np.eye(5)) + np.kron(
        np.eye(n_prof), np.diag([0, 0, 0, CURL_SHRINK, CURL_SHRINK])
    )
    reg += 1e-6 * np.eye(len(reg))
    wgt = core.astype(float)
    bf = bo
    for _ in range(3):
        # errors-in-variables: regress n on the feet of the points on the
        # current profile, not on their noisy b (which flattens a V fold)
        AtA, Atb = profile_normal_equations(bf, ww, jj, wgt, rhs, n_prof)
        AtA, Atb = AtA[:-5, :-5], Atb[:-5]
        lam = 1e-2 * np.trace(AtA) / AtA.shape[0]
        coef = np.linalg.solve(AtA + lam * reg, Atb)
        bf, res = profile_foot(bo, rhs, coef.reshape(n_prof, 5), jj, ww)
        wgt = _tukey_weights(res, core, w0)
    prof = coef.reshape(n_prof, 5) * w0 ** np.array([1.0, 0.0, 0.0, -1.0, -1.0])
    return fr0._like(across=B, normal=N, s_profile=s_prof, profile=prof, sigma_h_m=1.0)


@numba.njit(cache=True, nogil=True)
def _tukey_weights(res: np.ndarray, core: np.ndarray, w0: float) -> np.ndarray:  # pragma: no cover - compiled
    """Tukey biweights (c = 4.685 robust sigmas) of the profile residuals ``res * w0`` (``res`` scaled in
    place), 0 off the core; the sigma is 1.4826 x the core's median absolute residual (+ 1e-12).
    The numpy expressions' arithmetic (``np.median``'s middle value, or the mean of the two)."""
    n = res.shape[0]
    m = 0
    for i in range(n):
        res[i] *= w0
        if core[i]:
            m += 1
    a = np.empty(m)
    q = 0
    for i in range(n):
        if core[i]:
            a[q] = abs(res[i])
            q += 1
    out = np.zeros(n)
    if m == 0:  # numpy: a NaN median, so no weight anywhere
        return out
    sig = 1.4826 * np.median(a) + 1e-12
    cut = 4.685 * sig
    for i in range(n):
        x = res[i] / cut
        u2 = x * x
        if u2 < 1 and core[i]:
            out[i] = (1 - u2) * (1 - u2)
    return out


def _measure(
    fr: LeafFrame, pts: np.ndarray, core: np.ndarray | None = None, s: np.ndarray | None = None
) -> tuple[LeafFrame, LeafCoords]:
    """Coordinates of ``pts`` in the fitted frame, their thickness, spacing, inliers and the robust ends.

    ``core`` (points near the midrib curve, as in the fit) is recomputed when not given; so
    is ``s`` (the points' projection on the frame's midrib, which the fit already made).
    """
    s_, t_, h_, surf = fr._local_feet(pts, fr.project(pts) if s is None else s)
    if core is None:
        dist = fr._distance(pts, s_)
        core = dist <= 2.0 * partition_quantile(dist, 0.9)
    sig_h = 1.4826 * float(np.median(np.abs(h_[core]))) + 1e-12
    near = core & (np.abs(h_) <= 3.5 * sig_h)
    spacing, inlier, table = spacing_slab_table(s_, t_, h_, near, sigma_h=sig_h)
    # the inliers' normal noise (area.leaf_surface's blur) on the same kNN table, not a second tree
    noise = None if table is None else normal_noise_in(s_, t_, h_, inlier, table)
    # frame.coords(pts) of the final frame: (s, t, h) do not depend on base_s, tip_s, spacing
    lc = LeafCoords(s_, t_, h_, inlier, surf, noise)
    base, tip = robust_end(lc.s[lc.inlier], side=-1), robust_end(lc.s[lc.inlier], side=1)
    return fr._like(base_s=base, tip_s=tip, spacing_m=spacing, sigma_h_m=sig_h), lc
