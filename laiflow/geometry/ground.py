"""Ground (soil) plane by RANSAC (Zermas et al. 2017, Section III-A), robust to plant-dominated scenes."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from laiflow.geometry.projected import plane_basis
from laiflow.geometry.spacing import as_points, unit_vector

__all__ = ["GroundFit", "fit_ground_plane"]

logger = logging.getLogger(__name__)

_BATCH = 256  # hypotheses scored per matrix product
_SAMPLE = 20000  # points hypotheses are scored on
_TOP = 16  # best hypotheses refined on the sample (local optimisation)
_FINAL = 6  # distinct planes evaluated on the evaluation sample
_EVAL = 200_000  # points the distinct planes are refined and tested on; the winner is refined on all
_SLAB = 0.05  # share of the sample, lowest along a direction, that extreme triples come from
_PER_DIRECTION = 16  # extreme triples per candidate direction
_BASE_PERCENTILE = 1.0  # fallback base plane: this percentile of heights along up
_STABLE = 0.95  # median |cos| between neighbouring local normals at which their scale is accepted
_ALIGN_POINTS = 1000  # band points the surface alignment is measured on


@dataclass(frozen=True, eq=False)
class GroundFit:
    """A ground plane ``normal . x + offset = 0``.

    Attributes
    ----------
    normal : (3,) ndarray of float
        Unit normal, oriented towards the plants.
    offset : float
        The plane's ``d``, in the units of the points.
    inliers : (N,) ndarray of bool
        Points within the threshold of the plane (all False when not found).
    found : bool
        Whether a soil plane was found. When False the plane is the fallback
        base (see :func:`fit_ground_plane`).
    reason : str
        One line: what was found, or why no ground was accepted.
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    found: bool
    reason: str


def _extreme_directions(sample: np.ndarray, up: np.ndarray | None, cos_max: float, count: int,
                        gen: np.random.Generator) -> np.ndarray:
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


def _hypotheses(sample: np.ndarray, count: int, up: np.ndarray | None, cos_max: float,
                gen: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Plane normals (M, 3) and a point on each (M, 3) from random triples.

    Three kinds of triples share `count`: global (three random points),
    local (a random point and two of its nearest neighbours, ~1 % of the
    sample) and extreme (three of the lowest `_SLAB` of the points along a
    candidate up direction from :func:`_extreme_directions`). The last two
    keep hitting the soil likely when it holds only a few percent of the points.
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


def _score(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, thr: float, up: np.ndarray | None):
    """Orient planes (towards `up`, or towards the majority side) and score them.

    Score = inliers - points below: the soil has the plants on one side, a
    leaf has plants (and soil) on both. `points` may be float32 (batch
    scoring on the recentred sample) or float64.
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


def _refine(points, normal, offset, thr, up, cos_max, iterations):
    """Least-squares (PCA) refit on the inliers, keeping the orientation and the tilt limit."""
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


def _soil_band(dist: np.ndarray, thr: float) -> float:
    """Half-thickness of the slab the acceptance tests use: the threshold, widened for rough soil.

    2.5 robust standard deviations (1.4826 MAD) of the distances within
    3 thresholds of the plane, clipped to [thr, 3 thr]. Thin soil keeps the
    threshold; soil rougher than the threshold is judged as the slab it
    really fills, not as a surface with most of its points "beside" it.
    """
    near = dist[np.abs(dist) <= 3 * thr]
    if near.size < 3:
        return thr
    sigma = 1.4826 * float(np.median(np.abs(near - np.median(near))))
    return float(np.clip(2.5 * sigma, thr, 3 * thr))


def _extent_and_fill(points: np.ndarray, inliers: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """How much of the cloud's footprint the inliers span, and how evenly they fill their own span.

    Both are measured on the plane, in the inliers' principal axes. extent:
    the inliers' 5-95 % range along their minor axis over the whole cloud's
    5-95 % range along that axis (a leaf, a stem or a strip is narrow).
    fill: share of the cells of the inliers' 2.5-97.5 % rectangle holding an
    inlier, with cells sized for ~8 inliers each if they were spread evenly
    and at least 64 cells (a set of scattered leaf tips, a line with strays,
    or a handful of points fills little).
    """
    uv = points @ plane_basis(normal).T
    uv_in = uv[inliers]
    c = uv_in - uv_in.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    ab = uv_in @ vecs  # column 0: minor axis, column 1: major axis
    span_in = np.subtract(*np.percentile(ab[:, 0], [95, 5]))
    span_all = np.subtract(*np.percentile(uv @ vecs[:, 0], [95, 5]))
    extent = float(span_in / span_all) if span_all > 0 else 0.0
    lo = np.percentile(ab, 2.5, axis=0)
    hi = np.percentile(ab, 97.5, axis=0)
    inside = ((ab >= lo) & (ab <= hi)).all(axis=1)
    area = float(np.prod(hi - lo))
    if not area > 0 or inside.sum() < 8:
        return extent, 0.0
    cell = math.sqrt(area / max(inside.sum() / 8.0, 64.0))
    shape = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64), 1)
    ij = np.minimum(((ab[inside] - lo) / cell).astype(np.int64), shape - 1)
    occupied = np.unique(ij[:, 0] * shape[1] + ij[:, 1]).size
    return extent, occupied / float(np.prod(shape))


def _local_normals(surface: np.ndarray, tree: cKDTree, at: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (M, 3) of the `k`-nearest-neighbour patches of `surface` around `at` (M, 3),
    and the neighbours' rows (M, k)."""
    _, nbr = tree.query(at, k=k, workers=-1)
    nbr = nbr.reshape(len(at), k)
    q = surface[nbr]
    q = q - q.mean(axis=1, keepdims=True)
    return np.linalg.eigh(np.einsum("mki,mkj->mij", q, q))[1][:, :, 0], nbr


def _surface_alignment(surface: np.ndarray, tree: cKDTree, at: np.ndarray, normal: np.ndarray) -> float:
    """Whether points lie on a surface *in* the plane (soil) or on surfaces crossing it (leaves).

    Median |cos| between `normal` and the local surface normals at `at`
    ((M, 3), the band's points). A local normal is the smallest principal
    axis of the k nearest of the distinct points `surface` (`tree` is built
    on them), at the smallest k in 16, 32, ..., 256 whose normals are stable
    (median |cos| >= 0.95 between a point's normal and that of its (k/2)-th
    neighbour): k = 16 on clean surfaces (a patch a few spacings wide,
    narrower than a leaf), more where noise is thicker than the spacing.
    """
    if len(at) == 0 or len(surface) < 4:
        return 0.0
    for k in (16, 32, 64, 128, 256):
        k = min(k, len(surface))
        v, nbr = _local_normals(surface, tree, at, k)
        w, _ = _local_normals(surface, tree, surface[nbr[:, k // 2]], k)
        if np.median(np.abs(np.einsum("ij,ij->i", v, w))) >= _STABLE or k == len(surface):
            break
    return float(np.median(np.abs(v @ normal)))


def _candidates(sample: np.ndarray, count: int, threshold: float, up: np.ndarray | None, cos_max: float,
                gen: np.random.Generator) -> list[tuple[np.ndarray, float]]:
    """Up to `_FINAL` distinct planes ``(normal, offset)``: the best-scoring hypotheses, refined on `sample`."""
    normals, anchors = _hypotheses(sample, count, up, cos_max, gen)
    if up is not None:
        normals = normals * np.where(normals @ up < 0, -1.0, 1.0)[:, None]
        keep = normals @ up >= cos_max
        normals, anchors = normals[keep], anchors[keep]
    if len(normals) == 0:
        return []
    best_n, best_d, best_s = [], [], []
    sample32 = sample.astype(np.float32)
    for lo in range(0, len(normals), _BATCH):
        nb = normals[lo:lo + _BATCH]
        n_, d_, s_, _, _ = _score(sample32, nb, -np.einsum("ij,ij->i", nb, anchors[lo:lo + _BATCH]), threshold, up)
        best_n.append(n_)
        best_d.append(d_)
        best_s.append(s_)
    normals, offsets, scores = np.vstack(best_n), np.concatenate(best_d), np.concatenate(best_s)
    refined = []  # local optimisation of the best hypotheses on the sample
    for i in np.argsort(-scores, kind="stable")[:_TOP]:
        n, d = _refine(sample, normals[i], float(offsets[i]), threshold, up, cos_max, 5)
        n2, d2, s2, _, _ = _score(sample, n[None], np.array([d]), threshold, up)
        refined.append((int(s2[0]), n2[0], float(d2[0])))
    refined.sort(key=lambda r: -r[0])
    distinct: list[tuple[np.ndarray, float]] = []
    for _, n, d in refined:
        if all(n @ m < math.cos(math.radians(2.0)) or abs(d - e) > threshold for m, e in distinct):
            distinct.append((n, d))
        if len(distinct) == _FINAL:
            break
    return distinct


def _evaluate(ev: np.ndarray, planes: list[tuple[np.ndarray, float]], threshold: float, up: np.ndarray | None,
              cos_max: float, limits: tuple[float, ...], gen: np.random.Generator,
              n_all: int) -> tuple[tuple[int, np.ndarray, float, str] | None, list[tuple[int, str]]]:
    """Refine each plane on `ev` and apply the soil tests of :func:`fit_ground_plane`.

    Returns the best passing ``(score, normal, offset, facts)`` or None, and
    ``(score, problems)`` of each failing plane.
    """
    min_fill, min_extent, max_below, min_prominence, min_alignment = limits
    best: tuple[int, np.ndarray, float, str] | None = None
    failures: list[tuple[int, str]] = []
    surf: tuple[np.ndarray, cKDTree] | None = None  # the distinct points of ev and their tree, built once
    for n, d in planes:
        n, d = _refine(ev, n, d, threshold, up, cos_max, 3)
        n_, d_, s_, n_in, below = _score(ev, n[None], np.array([d]), threshold, up)
        n, d, score, n_in, below = n_[0], float(d_[0]), int(s_[0]), int(n_in[0]), int(below[0])
        dist = ev @ n + d
        band = _soil_band(dist, threshold)
        near = np.abs(dist) <= band
        n_near = int(near.sum())
        shoulder = 0.5 * float(((np.abs(dist) > band) & (np.abs(dist) <= 3 * band)).sum())
        below_frac = float((dist < -band).sum()) / max(len(ev) - n_near, 1)
        extent, fill = _extent_and_fill(ev, near, n) if n_near >= 3 else (0.0, 0.0)
        facts = (
            f"band {band / threshold:.2g} x threshold, fill {fill:.2f}, "
            f"extent {extent:.2f}, {below_frac:.1%} of other points below, "
            f"{shoulder * n_all / len(ev):.0f} in each side slab"
        )
        problems = []
        if fill < min_fill:
            problems.append(f"fill {fill:.2f} < {min_fill:g}")
        if extent < min_extent:
            problems.append(f"extent {extent:.2f} < {min_extent:g}")
        if n_near < min_prominence * shoulder or n_in < 3:
            problems.append(f"{n_near} points in the band vs {shoulder:.0f} in the slabs beside it: not a surface")
        if below_frac > max_below:
            problems.append(f"{below_frac:.1%} below > {max_below:.0%}")
        if not problems:  # the costlier test last, on planes that pass the others
            at = np.flatnonzero(near)
            at = gen.choice(at, _ALIGN_POINTS, replace=False) if len(at) > _ALIGN_POINTS else at
            if surf is None:
                surf = (ev, cKDTree(ev))
                if (surf[1].query(ev[at], k=2, workers=-1)[0][:, 1] == 0).any():
                    uniq = np.unique(ev, axis=0)  # duplicates make degenerate (and falsely stable) patches
                    surf = (uniq, cKDTree(uniq))
            align = _surface_alignment(*surf, ev[at], n)
            facts += f", alignment {align:.2f}"
            if align < min_alignment:
                problems.append(f"alignment {align:.2f} < {min_alignment:g}: surfaces cross the plane (leaves), "
                                "not lie in it")
        logger.debug("ground candidate n=%s d=%.6g score=%d: %s", np.round(n, 4), d, score, facts)
        if problems:
            failures.append((score, "; ".join(problems)))
        elif best is None or score > best[0]:
            best = (score, n, d, facts)
    return best, failures


def _base_plane(points: np.ndarray, up_hint: np.ndarray | None, reason: str,
                centre: np.ndarray | None = None) -> GroundFit:
    """The fallback plane: normal up, through the low percentile of heights (`points` minus `centre`)."""
    up = up_hint if up_hint is not None else np.array([0.0, 0.0, 1.0])
    offset = -float(np.percentile(points @ up, _BASE_PERCENTILE)) if len(points) else 0.0
    if centre is not None:
        offset -= float(up @ centre)
    logger.info("no ground plane: %s", reason)
    return GroundFit(up.copy(), offset, np.zeros(len(points), dtype=bool), False, reason)


def fit_ground_plane(
    points: np.ndarray,
    *,
    threshold: float,
    up_hint: np.ndarray | None = None,
    max_tilt_deg: float = 45.0,
    iterations: int = 1000,
    rng: np.random.Generator | int | None = 0,
    min_fill: float = 0.4,
    min_extent: float = 0.4,
    max_below: float = 0.2,
    min_prominence: float = 3.0,
    min_alignment: float = 0.65,
) -> GroundFit:
    """Find the soil plane of a scene of plants by RANSAC, or say there is none.

    Planes through random point triples (global, local, and from the lowest
    points along inward normals of large convex-hull faces) are scored
    in batches on a random sample of at most 20 000 points by ``inliers -
    points below``, each plane oriented towards ``up_hint`` or, without
    it, towards the side holding more points. A leaf has plants (and the
    soil) on both sides, the soil has them on one, so the soil wins even when
    the plants hold most points. The best planes are refined by least squares
    on their inliers (locally optimised RANSAC), first on the sample and then
    on a random evaluation sample of at most 200 000 points (the whole cloud
    when smaller), where the best-scoring one that looks like soil is kept;
    that plane gets a last least-squares refinement on the whole cloud, and
    `inliers` are counted on the whole cloud. The tests are ratios, so
    testing on a sample changes them only by sampling noise. When no plane
    passes, a second round of hypotheses is drawn from the sample without the
    rejected planes' slabs (a plant's leaf plane can outscore soil holding a
    few percent of the points and crowd it out of the first round).
    The tests below use a slab around the plane of half-thickness the
    threshold, widened up to 3 thresholds when the soil is rougher than the
    threshold (2.5 robust standard deviations of the nearby distances):

    * extent: along their own narrowest in-plane axis the slab's points span at
      least `min_extent` of the cloud's 5-95 % range (a leaf, a stem or a
      leaf strip is narrow beside the scene; soil spans it);
    * fill: they occupy at least `min_fill` of the cells of their own span
      (cells sized for ~8 points each, at least 64 cells), so scattered leaf tips touching
      a common plane, or a stem line with strays, are not soil;
    * one-sidedness: at most `max_below` of the points off the slab lie below it;
    * in-plane surface: the median |cos| between the plane normal and the local
      surface normals of the slab's points is at least `min_alignment` (soil
      lies in its plane; the leaves of a corn plant, distichous, have their
      midribs in one vertical plane but their blades cross it, so a plant cut
      out of its soil is not taken for soil). Local normals come from the
      k nearest neighbours, k the smallest of 16, 32, ..., 256 at which
      neighbouring normals agree (a patch a few spacings wide on clean
      surfaces, narrower than a leaf; wider where noise exceeds the spacing);
    * surface: the slab holds at least `min_prominence` times as many points
      as an equally thick slab beside it (mean of the slabs between 1 and 3
      half-thicknesses above and below), so a plane slicing through scattered
      noise, or bounding it, is not soil.

    Parameters
    ----------
    points : (N, 3) ndarray of float, any length unit
    threshold : float
        Inlier distance to the plane, in the units of `points` (typically a
        few point spacings).
    up_hint : (3,) ndarray of float, optional
        Known up direction; only planes within `max_tilt_deg` of it are
        considered and the normal is oriented along it.
    max_tilt_deg : float
        Largest angle between the plane normal and `up_hint`, degrees.
    iterations : int
        Number of RANSAC hypotheses.
    rng : numpy.random.Generator or int or None
    min_extent, min_fill, max_below, min_prominence, min_alignment : float
        Acceptance tests above (fractions, ratio, cosine); a plane failing any
        is not soil. Measured on synthetic scenes: soil aligns 0.91-1.0 (rough,
        noisy, tilted, plant-dominated), a plant's leaf plane 0.15-0.45.

    Returns
    -------
    GroundFit
        When no plane passes (a plant cut out of its pot, a cropped scan, a
        potted plant whose soil disc is small beside its leaves), ``found`` is
        False, `reason` says why, `inliers` is all False and the plane is the
        fallback base: normal `up_hint` (or the input's +z, the convention of
        LAS files and most scanners), through the 1st percentile of the
        heights along it. No guess of up from the cloud's shape is made: the
        principal axes of a plant are not reliable (corn leaves at V5-V10
        often span more than the plant is tall, and their azimuths are
        uneven), so a cloud whose z is not up needs `up_hint`.
    """
    pts = as_points(points)
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0, got {threshold}")
    up = None
    if up_hint is not None:
        up = unit_vector(up_hint, name="up_hint")
    if len(pts) < 3:
        return _base_plane(pts, up, f"only {len(pts)} points; a plane needs at least 3")
    gen = np.random.default_rng(rng)
    centre = pts.mean(axis=0)
    pts = pts - centre  # planes are fitted in a recentred frame (float32 batch scoring)
    cos_max = math.cos(math.radians(max_tilt_deg))
    sample = pts if len(pts) <= _SAMPLE else pts[gen.choice(len(pts), _SAMPLE, replace=False)]

    distinct = _candidates(sample, max(int(iterations), 3), threshold, up, cos_max, gen)
    if not distinct:
        return _base_plane(pts, up, f"no plane within {max_tilt_deg:g} deg of up_hint among the hypotheses", centre)
    # refine and test the distinct planes on an evaluation sample (the whole cloud when small)
    ev = pts if len(pts) <= _EVAL else pts[gen.choice(len(pts), _EVAL, replace=False)]
    limits = (min_fill, min_extent, max_below, min_prominence, min_alignment)
    best, failures = _evaluate(ev, distinct, threshold, up, cos_max, limits, gen, len(pts))
    if best is None:
        # second pass without the rejected planes' slabs: a plant's leaf plane can outscore a
        # soil holding a few percent of the points, so that no soil candidate made the list
        rest = np.ones(len(sample), dtype=bool)
        for n, d in distinct:
            rest &= np.abs(sample @ n + d) > 3 * threshold
        if rest.sum() >= 3:
            again = _candidates(sample[rest], max(int(iterations), 3), threshold, up, cos_max, gen)
            best, more = _evaluate(ev, again, threshold, up, cos_max, limits, gen, len(pts))
            failures += more
    if best is None:
        why = max(failures, key=lambda f: f[0])[1] if failures else "no candidate plane"
        return _base_plane(
            pts, up,
            f"no plane looks like soil (best candidate: {why}); pass up_hint or a scene with visible soil",
            centre,
        )
    _, n, d, facts = best
    if ev is not pts:  # final least-squares refinement of the winner on every point
        n, d = _refine(pts, n, d, threshold, up, cos_max, 3)
    dist = pts @ n + d
    inl = np.abs(dist) <= threshold
    n_in = int(inl.sum())
    facts = f"{n_in} inliers ({n_in / len(pts):.1%}), {facts}"
    logger.info("ground plane found: %s", facts)
    return GroundFit(n, d - float(n @ centre), inl, True, f"ground plane: {facts}")
