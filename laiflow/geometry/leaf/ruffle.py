"""The area a leaf's ruffles add to its smooth mid-surface, from the points' own heights above it.

A ruffled or wavy margin undulates about the leaf frame's smooth mid-surface; a lattice put on
that surface measures the smooth sheet and misses the waves' extra area. The heights ``h`` of the
points above the surface hold the waves and the scan's noise together. Fitting a plane to each
point's nearest neighbours in ``(s, t)`` gives the local slope of ``h``; the noise adds to the
squared slope, on average, the trace of the least-squares covariance ``sigma**2 (X^T X)^-1``
(``sigma**2`` from the fit's own residuals); its share of ``sqrt(1 + |g|**2)`` (second order in
the noise) is taken off. The surface over a smooth sheet with a height field ``h``
is ``sqrt(1 + |grad h|**2)`` times the sheet's area.

* :func:`surface_slopes`: each point's local slope of ``h`` and its noise covariance.
* :func:`ruffle_factors`: per point ``sqrt(1 + |grad h|**2)``, the noise's part taken off.
* :func:`cell_factors`: the mean factor of the points over each lattice square.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import chi2

__all__ = [
    "RUFFLE_FALSE_ALARM",
    "RUFFLE_MAX_NEIGHBOURS",
    "RUFFLE_NEIGHBOURS",
    "RUFFLE_NOISE_SLOPE2",
    "cell_factors",
    "neighbours_for",
    "rough_fits",
    "ruffle_factors",
    "surface_slopes",
]

#: Fewest nearest neighbours in ``(s, t)`` (the point included) whose plane gives a point's slope
#: of ``h`` in :func:`ruffle_factors` (12: a disc of about 2 point spacings, which cuts the slope
#: of a 5 cm ruffle sampled at 3 mm by a few %, -1.3 % of a 10 mm-ruffled strip's area against
#: -2.8 % at 24; not tuned: the smallest disc whose plane fit has 9 residual degrees of freedom).
RUFFLE_NEIGHBOURS = 12

#: Largest noise variance of the slope (trace of its covariance, dimensionless) a leaf's plane
#: fits may have in :func:`ruffle_factors`: past it the neighbourhood grows (the noise variance
#: falls as 1/k**2) until it is met (0.05: the second-order noise correction is then exact to
#: about 0.1 % of the area; at 0.2 a flat 2.3 mm-noisy strip gains +3 %, not tuned).
RUFFLE_NOISE_SLOPE2 = 0.05

#: Share of a smooth noisy sheet's plane fits that :func:`rough_fits` may call rough (their
#: residual variance past the chi-square quantile of the leaf's noise): those points add no
#: ruffle area (0.001: a false alarm costs a flat blade nothing, its factors average 1; not tuned).
RUFFLE_FALSE_ALARM = 0.001

#: Most neighbours per plane fit in :func:`ruffle_factors` (96, about 5.5 spacings: a ruffle
#: shorter than ~4 times that is mostly averaged out; not tuned).
RUFFLE_MAX_NEIGHBOURS = 96


def surface_slopes(
    s: np.ndarray, t: np.ndarray, h: np.ndarray, *, k: int = RUFFLE_NEIGHBOURS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares slope of the height field ``h(s, t)`` at each point, and its noise covariance.

    Parameters
    ----------
    s, t, h : (n,) ndarray of float, metres
        Leaf coordinates of the (inlier) points.
    k : int
        Neighbours per plane fit (the point included), at least 4.

    Returns
    -------
    grad : (n, 2) ndarray of float
        ``(dh/ds, dh/dt)`` of the plane through the point's ``k`` nearest neighbours in ``(s, t)``.
    cov : (n, 2, 2) ndarray of float
        ``sigma**2 (X^T X)^-1``, ``sigma**2`` the plane's residual variance (``k - 3`` degrees of
        freedom): the slope's noise covariance.
    var : (n,) ndarray of float, square metres
        That residual variance ``sigma**2``.

    Examples
    --------
    Pure noise (2 mm) on a flat blade: the slopes' mean square is their noise covariance's trace:

    >>> gen = np.random.default_rng(0)
    >>> s, t = gen.random((2, 4000)) * [[0.5], [0.08]]
    >>> g, c, _ = surface_slopes(s, t, gen.normal(0, 0.002, 4000))
    >>> round(float(np.mean((g**2).sum(1)) / np.mean(np.trace(c, axis1=1, axis2=2))), 1)
    1.0
    """
    st = np.column_stack([np.asarray(s, float), np.asarray(t, float)])
    hv = np.asarray(h, float)
    n = len(st)
    k = int(min(k, n))
    if k < 4:
        return np.zeros((n, 2)), np.zeros((n, 2, 2)), np.zeros(n)
    _, nb = cKDTree(st).query(st, k)
    x, y, z = st[nb, 0], st[nb, 1], hv[nb]
    x = x - x.mean(axis=1, keepdims=True)
    y = y - y.mean(axis=1, keepdims=True)
    z = z - z.mean(axis=1, keepdims=True)
    sxx, syy, sxy = (x * x).sum(1), (y * y).sum(1), (x * y).sum(1)
    sxz, syz = (x * z).sum(1), (y * z).sum(1)
    det = np.maximum(sxx * syy - sxy * sxy, 1e-300)
    gx = (syy * sxz - sxy * syz) / det
    gy = (sxx * syz - sxy * sxz) / det
    res = z - gx[:, None] * x - gy[:, None] * y
    var = _noise_variance(x, y, res) if k >= 10 else (res * res).sum(1) / (k - 3)
    cov = np.stack([np.stack([syy, -sxy], -1), np.stack([-sxy, sxx], -1)], -2) * (var / det)[:, None, None]
    return np.c_[gx, gy], cov, var


def _noise_variance(x: np.ndarray, y: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Residual variance (``k - 6`` degrees of freedom) of the plane residuals ``res`` (n, k) after a quadratic.

    The plane's own residuals hold the surface's curvature over the neighbourhood too (a ruffle's
    crest); a quadratic in the centred ``x, y`` takes it out, so what is left is the noise.
    """
    k = res.shape[1]
    q = np.stack([x * x, x * y, y * y], -1)
    q = q - q.mean(axis=1, keepdims=True)
    a = np.stack([x, y], -1)
    # quadratic terms less their least-squares part along the plane's x, y (the plane is fitted already)
    ata = np.einsum("nki,nkj->nij", a, a)
    atq = np.einsum("nki,nkj->nij", a, q)
    q = q - np.einsum("nki,nij->nkj", a, np.linalg.solve(ata + 1e-300 * np.eye(2), atq))
    qtq = np.einsum("nki,nkj->nij", q, q)
    qtr = np.einsum("nki,nk->ni", q, res)
    scale = np.maximum(np.trace(qtq, axis1=1, axis2=2), 1e-300)[:, None, None]
    c = np.linalg.solve(qtq / scale + 1e-12 * np.eye(3), (qtr / scale[:, :, 0])[..., None])[..., 0]
    rest = res - np.einsum("nkj,nj->nk", q, c)
    return (rest * rest).sum(1) / (k - 6)


def neighbours_for(s: np.ndarray, t: np.ndarray, h: np.ndarray) -> int:
    """Neighbours per plane fit whose slope noise variance meets :data:`RUFFLE_NOISE_SLOPE2`.

    The median trace of the slope covariance at :data:`RUFFLE_NEIGHBOURS` neighbours, scaled by
    ``(k0 / k)**2`` (the plane's spread grows as ``k`` points of a disc, its noise stays),
    between :data:`RUFFLE_NEIGHBOURS` and :data:`RUFFLE_MAX_NEIGHBOURS`.
    """
    _, c, _ = surface_slopes(s, t, h, k=RUFFLE_NEIGHBOURS)
    if len(c) == 0:
        return RUFFLE_NEIGHBOURS
    tr = float(np.median(np.trace(c, axis1=1, axis2=2)))
    k = int(np.ceil(RUFFLE_NEIGHBOURS * np.sqrt(max(tr, 0.0) / RUFFLE_NOISE_SLOPE2)))
    return int(np.clip(k, RUFFLE_NEIGHBOURS, RUFFLE_MAX_NEIGHBOURS))


def ruffle_factors(s: np.ndarray, t: np.ndarray, h: np.ndarray, *, k: int | None = None) -> np.ndarray:
    """Surface over sheet area at each point, ``sqrt(1 + |grad h|**2)``, with the noise's own part taken off.

    With the measured slope ``g = grad h + e`` and the noise ``e`` of covariance ``C``
    (:func:`surface_slopes`), ``E sqrt(1 + |g|**2)`` exceeds the true factor by
    ``trace(H C) / 2`` to second order, ``H`` the Hessian of ``sqrt(1 + |g|**2)``:
    ``((1 + |g|**2) trace(C) - g^T C g) / (1 + |g|**2)**1.5``; that is subtracted, per point
    (a point's factor may be below 1; their mean is unbiased).

    Parameters
    ----------
    s, t, h : (n,) ndarray of float, metres
    k : int, optional
        Neighbours per plane fit; default :func:`neighbours_for` the leaf.

    Returns
    -------
    (n,) ndarray of float

    Examples
    --------
    A flat noisy blade (2 mm) keeps its area; a 5 mm wave of 5 cm wavelength along ``s`` adds
    ``mean sqrt(1 + (0.2 pi cos)**2) - 1 = 9.3 %``; the plane fits over about two spacings
    smooth the wave a little (8 %; with 0.5 mm noise: a noiseless sheet's residuals are its
    cubic terms alone, which :func:`rough_fits` finds rough at the wave's inflections):

    >>> gen = np.random.default_rng(0)
    >>> s, t = gen.random((2, 4000)) * [[0.5], [0.08]]
    >>> round(float(np.mean(ruffle_factors(s, t, gen.normal(0, 0.002, 4000)))), 2)
    1.0
    >>> wave = 0.005 * np.sin(2 * np.pi * s / 0.05) + gen.normal(0, 0.0005, 4000)
    >>> round(float(np.mean(ruffle_factors(s, t, wave))), 2)
    1.08
    """
    k = neighbours_for(s, t, h) if k is None else int(k)
    g, c, var = surface_slopes(s, t, h, k=k)
    q = 1.0 + (g * g).sum(1)
    gcg = np.einsum("ni,nij,nj->n", g, c, g)
    f = np.sqrt(q) - 0.5 * (q * np.trace(c, axis1=1, axis2=2) - gcg) / q**1.5
    return np.where(rough_fits(var, min(k, len(f))), 1.0, f)


def rough_fits(var: np.ndarray, k: int) -> np.ndarray:
    """Plane fits whose residual variance is too large for one smooth sheet with the leaf's noise.

    The leaf's noise variance is the median residual variance over the median of
    ``chi2(k - 3) / (k - 3)``; a fit past its ``1 - RUFFLE_FALSE_ALARM`` quantile mixes the blade
    with something off it (a piece of stem or of another leaf in the segment, a fold, a second
    layer of a rolled blade), whose steep "slopes" are not ruffles.
    """
    v = np.asarray(var, float)
    dof = int(k) - 3
    if len(v) == 0 or dof < 1:
        return np.zeros(len(v), bool)
    # (1 um)**2 floor: below any scan's noise, so a noiseless sheet's rounding is not "rough"
    sigma2 = max(float(np.median(v)) / (chi2.median(dof) / dof), 1e-12)
    return v > sigma2 * chi2.ppf(1.0 - RUFFLE_FALSE_ALARM, dof) / dof


def cell_factors(ns: np.ndarray, nt: np.ndarray, s: np.ndarray, t: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """Mean of the points' ``factors`` over each lattice square, by the square centre nearest each point.

    Parameters
    ----------
    ns, nt : (R, C) ndarray of float, metres
        Lattice nodes in leaf coordinates.
    s, t, factors : (n,) ndarray of float
        Points and their factors (:func:`ruffle_factors`).

    Returns
    -------
    (R-1, C-1) ndarray of float
        Squares no point falls nearest take the mean of all points (1 with none).
    """
    cs = 0.25 * (ns[:-1, :-1] + ns[:-1, 1:] + ns[1:, 1:] + ns[1:, :-1])
    ct = 0.25 * (nt[:-1, :-1] + nt[:-1, 1:] + nt[1:, 1:] + nt[1:, :-1])
    f = np.asarray(factors, float)
    if len(f) == 0:
        return np.ones(cs.shape)
    _, j = cKDTree(np.c_[cs.ravel(), ct.ravel()]).query(np.c_[s, t])
    count = np.bincount(j, minlength=cs.size)
    total = np.bincount(j, weights=f, minlength=cs.size)
    out = np.where(count > 0, total / np.maximum(count, 1), float(np.mean(f)))
    return out.reshape(cs.shape)
