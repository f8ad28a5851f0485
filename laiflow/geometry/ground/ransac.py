"""RANSAC plane hypotheses for the soil: random and extreme point triples, scored and refined in batches.

The hypothesise-and-score loop of Fischler & Bolles (1981) with the local least-squares
refinement of Chum et al. (2003), as :func:`~laiflow.geometry.ground.plane.fit_ground_plane`
uses them (references there).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

__all__ = ["plane_hypotheses", "refine_plane", "score_planes"]

_SLAB = 0.05  # share of the sample, lowest along a direction, that extreme triples come from
_PER_DIRECTION = 16  # extreme triples per candidate direction


def _extreme_directions(
    sample: np.ndarray, up: np.ndarray | None, cos_max: float, count: int, gen: np.random.Generator
) -> np.ndarray:
    """Candidate "up" directions: inward normals of large faces of the convex hull.

    The soil lies at an extremity of the cloud with everything on one side,
    so its normal is close to the inward normal of a large hull face. Faces
    are drawn with probability proportional to their area.
    """
    try:
        hull = ConvexHull(sample)
    except QhullError:
        return np.zeros((0, 3)) if up is None else up[None]
    inward = -hull.equations[:, :3]
    if up is not None:
        keep = inward @ up >= cos_max
        inward = inward[keep]
        area = _facet_areas(sample, hull.simplices[keep])
        if len(inward) == 0:
            return up[None]
    else:
        area = _facet_areas(sample, hull.simplices)
    if not area.sum() > 0:
        return np.zeros((0, 3)) if up is None else up[None]
    pick = gen.choice(len(inward), size=count, p=area / area.sum())
    dirs = inward[pick]
    return dirs if up is None else np.vstack([up, dirs])


def _facet_areas(points: np.ndarray, simplices: np.ndarray) -> np.ndarray:
    a, b, c = points[simplices[:, 0]], points[simplices[:, 1]], points[simplices[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _normals_of(sample: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (M, 3) of the planes through point triples, and a point on each."""
    p0, p1, p2 = sample[tri[:, 0]], sample[tri[:, 1]], sample[tri[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(normals, axis=1)
    scale = np.maximum(np.linalg.norm(p1 - p0, axis=1) * np.linalg.norm(p2 - p0, axis=1), 1e-300)
    ok = norm > 1e-6 * scale
    return normals[ok] / norm[ok, None], p0[ok]


def plane_hypotheses(
    sample: np.ndarray, count: int, up: np.ndarray | None, cos_max: float, gen: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Plane normals (M, 3) and a point on each (M, 3) from random triples.

    Three kinds of triples share `count`: global (three random points),
    local (a random point and two of its nearest neighbours, ~1 % of the
    sample) and extreme (three of the lowest `_SLAB` of the points along a
    candidate up direction from :func:`_extreme_directions`). The last two
    keep hitting the soil likely when it holds only a few percent of the points.

    Parameters
    ----------
    sample : (S, 3) ndarray of float
        The points the triples are drawn from.
    count : int
        Triples to draw (degenerate ones are dropped, so M <= count).
    up : (3,) ndarray of float or None
        Known up direction: extreme triples are taken along it and hull normals near it.
    cos_max : float
        Cosine of the largest tilt from ``up`` of a hull normal used.
    gen : numpy.random.Generator
    """
    s = len(sample)
    n_extreme = (2 * count) // 5
    n_local = (count - n_extreme) // 2
    n_global = count - n_extreme - n_local
    parts = [gen.integers(0, s, size=(n_global, 3))]
    if n_local:
        k = int(min(s - 1, max(16, s // 100)))
        seeds = gen.integers(0, s, size=n_local)
        _, nbr = cKDTree(sample).query(sample[seeds], k=k + 1, workers=-1)
        pick = gen.integers(1, k + 1, size=(n_local, 2))
        parts.append(np.c_[seeds, np.take_along_axis(nbr.reshape(n_local, k + 1), pick, axis=1)])
    n_dirs = max(1, n_extreme // _PER_DIRECTION)
    dirs = _extreme_directions(sample, up, cos_max, n_dirs, gen) if n_extreme else np.zeros((0, 3))
    if len(dirs):
        m = max(3, int(_SLAB * s))
        per = -(-n_extreme // len(dirs))
        for d in dirs:
            low = np.argpartition(sample @ d, min(m, s - 1))[:m]
            parts.append(low[gen.integers(0, len(low), size=(per, 3))])
    return _normals_of(sample, np.vstack(parts))


def score_planes(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, thr: float, up: np.ndarray | None):
    """Orient planes (towards `up`, or towards the majority side) and score them.

    Score = inliers - points below: the soil has the plants on one side, a
    leaf has plants (and soil) on both.

    Parameters
    ----------
    points : (N, 3) ndarray of float32 or float64
        Float32 for batch scoring on the recentred sample.
    normals : (P, 3) ndarray of float
        Unit normals of the planes ``normal . x + offset = 0``.
    offsets : (P,) ndarray of float
    thr : float
        Inlier distance, unit of `points`.
    up : (3,) ndarray of float or None

    Returns
    -------
    normals, offsets : (P, 3), (P,) ndarray
        The planes, oriented.
    score, n_in, below : (P,) ndarray of int
        Inliers minus points below, inliers, points below.
    """
    dist = points @ normals.T.astype(points.dtype) + offsets.astype(points.dtype)
    above = np.count_nonzero(dist > thr, axis=0)
    below = np.count_nonzero(dist < -thr, axis=0)
    n_in = len(points) - above - below
    if up is None:
        flip = below > above
        normals = np.where(flip[:, None], -normals, normals)
        offsets = np.where(flip, -offsets, offsets)
        below = np.where(flip, above, below)
    return normals, offsets, n_in - below, n_in, below


def refine_plane(points, normal, offset, thr, up, cos_max, iterations):
    """Least-squares (PCA) refit of a plane on its inliers, keeping the orientation and the tilt limit.

    Parameters
    ----------
    points : (N, 3) ndarray of float
    normal : (3,) ndarray of float
    offset : float
        The plane ``normal . x + offset = 0``.
    thr : float
        Inlier distance, unit of `points`.
    up : (3,) ndarray of float or None
        Known up: a refit tilted past ``cos_max`` from it stops the refinement.
    cos_max : float
    iterations : int
        Largest number of refits (it stops when the plane no longer moves).

    Returns
    -------
    normal : (3,) ndarray of float
    offset : float
    """
    n, d = normal, offset
    for _ in range(iterations):
        q = points[np.abs(points @ n + d) <= thr]
        if len(q) < 3:
            break
        c = q.mean(axis=0)
        q = q - c
        _, vecs = np.linalg.eigh(q.T @ q)
        m = vecs[:, 0] * (1.0 if vecs[:, 0] @ n >= 0 else -1.0)
        if up is not None and m @ up < cos_max:
            break
        converged = abs(m @ n) > 1 - 1e-12 and abs(-(m @ c) - d) < 1e-9 * thr
        n, d = m, float(-(m @ c))
        if converged:
            break
    return n, d
