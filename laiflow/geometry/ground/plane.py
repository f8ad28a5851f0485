"""Ground (soil) plane by RANSAC (Zermas et al. 2017, Section III-A), robust to plant-dominated scenes.

References
----------
.. [1] M. A. Fischler and R. C. Bolles, "Random sample consensus: a paradigm for model
   fitting with applications to image analysis and automated cartography,"
   *Communications of the ACM*, vol. 24, no. 6, pp. 381-395, 1981.
.. [2] O. Chum, J. Matas and J. Kittler, "Locally optimized RANSAC," in *Pattern
   Recognition (DAGM 2003)*, LNCS 2781, pp. 236-243, 2003.
.. [3] D. Zermas, V. Morellas, D. Mulla and N. Papanikolopoulos, "Estimating the leaf area
   index of crops through the evaluation of 3D models," in *Proc. IEEE/RSJ Int. Conf.
   Intelligent Robots and Systems (IROS)*, 2017, pp. 6155-6162.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points, unit_vector
from laiflow.geometry._core.spacing import point_spacing
from laiflow.geometry.ground.acceptance import extent_and_fill, soil_band, surface_alignment
from laiflow.geometry.ground.foot import fallback_base
from laiflow.geometry.ground.ransac import plane_hypotheses, refine_plane, score_planes

__all__ = ["GroundFit", "fit_ground_plane"]

logger = logging.getLogger(__name__)

_BATCH = 256  # hypotheses scored per matrix product
_SAMPLE = 20000  # points hypotheses are scored on
_TOP = 16  # best hypotheses refined on the sample (local optimisation)
_FINAL = 6  # distinct planes evaluated on the evaluation sample
_EVAL = 200_000  # points the distinct planes are refined and tested on; the winner is refined on all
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
    base : str
        How the plane was found: ``"soil plane"``, or the fallback's ``"stem foot at (x, y, z)"``
        (:func:`~laiflow.geometry.ground.foot.fallback_base`).
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    found: bool
    reason: str
    base: str = "soil plane"


def _candidates(
    sample: np.ndarray, count: int, threshold: float, up: np.ndarray | None, cos_max: float, gen: np.random.Generator
) -> list[tuple[np.ndarray, float]]:
    """Up to `_FINAL` distinct planes ``(normal, offset)``: the best-scoring hypotheses, refined on `sample`."""
    normals, anchors = plane_hypotheses(sample, count, up, cos_max, gen)
    if up is not None:
        normals = normals * np.where(normals @ up < 0, -1.0, 1.0)[:, None]
        keep = normals @ up >= cos_max
        normals, anchors = normals[keep], anchors[keep]
    if len(normals) == 0:
        return []
    best_n, best_d, best_s = [], [], []
    sample32 = sample.astype(np.float32)
    for lo in range(0, len(normals), _BATCH):
        nb = normals[lo : lo + _BATCH]
        n_, d_, s_, _, _ = score_planes(
            sample32, nb, -np.einsum("ij,ij->i", nb, anchors[lo : lo + _BATCH]), threshold, up
        )
        best_n.append(n_)
        best_d.append(d_)
        best_s.append(s_)
    normals, offsets, scores = np.vstack(best_n), np.concatenate(best_d), np.concatenate(best_s)
    refined = []  # local optimisation of the best hypotheses on the sample
    for i in np.argsort(-scores, kind="stable")[:_TOP]:
        n, d = refine_plane(sample, normals[i], float(offsets[i]), threshold, up, cos_max, 5)
        n2, d2, s2, _, _ = score_planes(sample, n[None], np.array([d]), threshold, up)
        refined.append((int(s2[0]), n2[0], float(d2[0])))
    refined.sort(key=lambda r: -r[0])
    distinct: list[tuple[np.ndarray, float]] = []
    for _, n, d in refined:
        if all(n @ m < math.cos(math.radians(2.0)) or abs(d - e) > threshold for m, e in distinct):
            distinct.append((n, d))
        if len(distinct) == _FINAL:
            break
    return distinct


def _evaluate(
    ev: np.ndarray,
    planes: list[tuple[np.ndarray, float]],
    threshold: float,
    up: np.ndarray | None,
    cos_max: float,
    limits: tuple[float, ...],
    gen: np.random.Generator,
    n_all: int,
) -> tuple[tuple[int, np.ndarray, float, str] | None, list[tuple[int, str]]]:
    """Refine each plane on `ev` and apply the soil tests of :func:`fit_ground_plane`.

    Returns the best passing ``(score, normal, offset, facts)`` or None, and
    ``(score, problems)`` of each failing plane.
    """
    min_fill, min_extent, max_below, min_prominence, min_alignment = limits
    best: tuple[int, np.ndarray, float, str] | None = None
    failures: list[tuple[int, str]] = []
    surf: tuple[np.ndarray, cKDTree] | None = None  # the distinct points of ev and their tree, built once
    for n, d in planes:
        n, d = refine_plane(ev, n, d, threshold, up, cos_max, 3)
        n_, d_, s_, n_in, below = score_planes(ev, n[None], np.array([d]), threshold, up)
        n, d, score, n_in, below = n_[0], float(d_[0]), int(s_[0]), int(n_in[0]), int(below[0])
        dist = ev @ n + d
        band = soil_band(dist, threshold=threshold)
        near = np.abs(dist) <= band
        n_near = int(near.sum())
        shoulder = 0.5 * float(((np.abs(dist) > band) & (np.abs(dist) <= 3 * band)).sum())
        below_frac = float((dist < -band).sum()) / max(len(ev) - n_near, 1)
        extent, fill = extent_and_fill(ev, near, n) if n_near >= 3 else (0.0, 0.0)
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
            align = surface_alignment(*surf, ev[at], n)
            facts += f", alignment {align:.2f}"
            if align < min_alignment:
                problems.append(
                    f"alignment {align:.2f} < {min_alignment:g}: surfaces cross the plane (leaves), not lie in it"
                )
        logger.debug("ground candidate n=%s d=%.6g score=%d: %s", np.round(n, 4), d, score, facts)
        if problems:
            failures.append((score, "; ".join(problems)))
        elif best is None or score > best[0]:
            best = (score, n, d, facts)
    return best, failures


def _base_plane(
    points: np.ndarray,
    up_hint: np.ndarray | None,
    reason: str,
    spacing: float | None,
    centre: np.ndarray | None = None,
) -> GroundFit:
    """The fallback plane: normal up, through the stem foot (:func:`~.foot.fallback_base`) of `points` - `centre`."""
    up = up_hint if up_hint is not None else np.array([0.0, 0.0, 1.0])
    if spacing is None:
        try:
            spacing = point_spacing(points) if len(points) >= 20 else 0.0
        except ValueError:  # every point at one place
            spacing = 0.0
    base = fallback_base(points, up=up, spacing=spacing)
    offset = base.offset
    if centre is not None:
        offset -= float(up @ centre)
    logger.info("no ground plane: %s", reason)
    return GroundFit(up.copy(), offset, np.zeros(len(points), dtype=bool), False, reason, base.how)


def fit_ground_plane(
    points: np.ndarray,
    *,
    threshold: float,
    up_hint: np.ndarray | None = None,
    max_tilt_deg: float = 45.0,
    iterations: int = 1000,
    rng: np.random.Generator | int | None = 0,
    spacing: float | None = None,
    min_fill: float = 0.4,
    min_extent: float = 0.4,
    max_below: float = 0.2,
    min_prominence: float = 3.0,
    min_alignment: float = 0.65,
) -> GroundFit:
    """Find the soil plane of a scene of plants by RANSAC, or say there is none.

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
        Seeds the hypotheses and the samples.
    spacing : float, optional
        Measured point spacing (unit of `points`) for the fallback base's stem search;
        measured here when not given.
    min_extent, min_fill, max_below, min_prominence, min_alignment : float
        The acceptance tests (Notes): fractions of the cloud's range and of the
        inliers' span, a fraction of the other points, a ratio of point counts, a
        median cosine. A plane failing any is not soil.

    Returns
    -------
    GroundFit
        When no plane passes (a plant cut out of its pot, a cropped scan, a
        potted plant whose soil disc is small beside its leaves), ``found`` is
        False, `reason` says why, `inliers` is all False and the plane is the
        fallback base: normal `up_hint` (or the input's +z, the convention of
        LAS files and most scanners), through the stem foot, the lowest compact
        stem section (:func:`~laiflow.geometry.ground.foot.fallback_base`; the
        lowest points when no stem column is found), never through the lowest
        point. No guess of up from the cloud's shape is made: the
        principal axes of a plant are not reliable (corn leaves at V5-V10
        often span more than the plant is tall, and their azimuths are
        uneven), so a cloud whose z is not up needs `up_hint`.

    Notes
    -----
    Planes through random point triples (global, local, and from the lowest
    points along inward normals of large convex-hull faces) [1]_ are scored in
    batches on a random sample of at most 20 000 points by ``inliers - points
    below``, each plane oriented towards ``up_hint`` or, without it, towards the
    side holding more points: a leaf has plants (and the soil) on both sides, the
    soil has them on one, so the soil wins even when the plants hold most points.
    The best planes are refined by least squares on their inliers (locally
    optimised RANSAC [2]_), first on the sample, then on a random evaluation sample
    of at most 200 000 points (the whole cloud when smaller), where the
    best-scoring one that looks like soil is kept; it gets a last least-squares
    refinement on the whole cloud, on which `inliers` are counted. When no plane
    passes, a second round of hypotheses is drawn without the rejected planes'
    slabs (a leaf plane can outscore soil holding a few percent of the points).

    The tests use a slab around the plane of half-thickness the threshold,
    widened up to 3 thresholds when the soil is rougher (2.5 robust standard
    deviations of the nearby distances); they are ratios, so a sample changes
    them only by sampling noise:

    * extent: along their own narrowest in-plane axis the slab's points span at
      least `min_extent` of the cloud's 5-95 % range (a leaf, a stem or a leaf
      strip is narrow beside the scene; soil spans it);
    * fill: they occupy at least `min_fill` of the cells of their own span
      (cells for ~8 points each, at least 64), so scattered leaf tips touching
      a common plane, or a stem line with strays, are not soil;
    * one-sidedness: at most `max_below` of the points off the slab lie below it;
    * in-plane surface: the median |cos| between the plane normal and the local
      surface normals of the slab's points is at least `min_alignment` (soil
      lies in its plane; a corn plant's blades cross the vertical plane of its
      midribs, so a plant cut out of its soil is not taken for soil); the local
      normals come from the k nearest neighbours, k the smallest of 16, 32, ...,
      256 at which neighbouring normals agree;
    * surface: the slab holds at least `min_prominence` times as many points as
      an equally thick slab beside it (the mean of the slabs between 1 and 3
      half-thicknesses above and below), so a plane slicing through scattered
      noise, or bounding it, is not soil.

    Examples
    --------
    A 1 m x 1 m soil patch 10 cm up (2 cm grid, 2 mm of roughness) and a stem rising from it:

    >>> gen = np.random.default_rng(0)
    >>> x, y = np.meshgrid(np.arange(50) * 0.02, np.arange(50) * 0.02)
    >>> soil = np.c_[x.ravel(), y.ravel(), 0.1 + 0.002 * gen.standard_normal(2500)]
    >>> z = np.linspace(0.1, 0.6, 200)
    >>> stem = np.c_[0.5 + 0.01 * np.cos(300 * z), 0.5 + 0.01 * np.sin(300 * z), z]
    >>> fit = fit_ground_plane(np.vstack([soil, stem]), threshold=0.01, rng=0)
    >>> fit.found, round(float(fit.normal[2]), 3), round(fit.offset, 3)
    (True, 1.0, -0.1)
    """
    pts = as_points(points)
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0, got {threshold}")
    up = None
    if up_hint is not None:
        up = unit_vector(up_hint, name="up_hint")
    if len(pts) < 3:
        return _base_plane(pts, up, f"only {len(pts)} points; a plane needs at least 3", spacing)
    gen = np.random.default_rng(rng)
    centre = pts.mean(axis=0)
    pts = pts - centre  # planes are fitted in a recentred frame (float32 batch scoring)
    cos_max = math.cos(math.radians(max_tilt_deg))
    sample = pts if len(pts) <= _SAMPLE else pts[gen.choice(len(pts), _SAMPLE, replace=False)]

    distinct = _candidates(sample, max(int(iterations), 3), threshold, up, cos_max, gen)
    if not distinct:
        return _base_plane(
            pts, up, f"no plane within {max_tilt_deg:g} deg of the up direction among the hypotheses", spacing, centre
        )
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
            pts,
            up,
            f"no plane looks like soil (best candidate: {why})",
            spacing,
            centre,
        )
    _, n, d, facts = best
    if ev is not pts:  # final least-squares refinement of the winner on every point
        n, d = refine_plane(pts, n, d, threshold, up, cos_max, 3)
    dist = pts @ n + d
    inl = np.abs(dist) <= threshold
    n_in = int(inl.sum())
    facts = f"{n_in} inliers ({n_in / len(pts):.1%}), {facts}"
    logger.info("ground plane found: %s", facts)
    return GroundFit(n, d - float(n @ centre), inl, True, f"ground plane: {facts}")
