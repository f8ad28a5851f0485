"""Pieces too small to be leaves of their plant: they join what they touch, or are no leaf.

Segmentation can leave fragments (a leaf tip cut off at a crossing, a top whorl split
into pieces, a tuft of noise): counted as leaves they inflate the leaf count and, measured
as leaves, add their own area estimate. A maize plant's leaves are of one order of size;
a piece holding a small share of the points of its plant's typical leaf is not one. It
joins the leaf (or stem) its points touch most, or, touching nothing, is unassigned.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points
from laiflow.geometry.area.projected import plane_basis

__all__ = ["MIN_LEAF_SHARE", "absorb_pieces", "small_pieces", "surrounds"]

#: Least points of a leaf relative to the median of its plant's leaves: 0.1. On the tune
#: scenes (exp1-exp6, seeds 0-4: 105 plants) the smallest true leaf of a plant holds at least
#: 0.149 of its plant's median (5th percentile 0.18; young top leaves, occluded low ones); the reported fragments
#: (top whorls in pieces of 7-21 cm2 beside leaves of 200-600 cm2) hold well under 0.1.
MIN_LEAF_SHARE = 0.1


def small_pieces(sizes: dict[int, int], owner: dict[int, int], *, min_share: float = MIN_LEAF_SHARE) -> list[int]:
    """Leaves holding fewer than `min_share` of the median points of their plant's leaves.

    Parameters
    ----------
    sizes : dict of int to int
        Points of each leaf id.
    owner : dict of int to int
        Plant of each leaf id (-1 or missing: no plant; such leaves are judged against all).
    min_share : float
        Share of the plant's median leaf.

    Returns
    -------
    list of int
        The leaf ids too small to be leaves, ascending. Plants with fewer than three
        leaves are not judged (no typical leaf to compare with).

    Examples
    --------
    >>> small_pieces({0: 900, 1: 1200, 2: 40, 3: 1000}, {0: 0, 1: 0, 2: 0, 3: 0})
    [2]
    """
    by_plant: dict[int, list[int]] = {}
    for lid in sizes:
        by_plant.setdefault(int(owner.get(lid, -1)), []).append(lid)
    out = []
    for ids in by_plant.values():
        if len(ids) < 3:
            continue
        med = float(np.median([sizes[i] for i in ids]))
        out += [i for i in ids if sizes[i] < min_share * med]
    return sorted(out)


def absorb_pieces(
    points: np.ndarray, leaf_id: np.ndarray, stem: np.ndarray, pieces: list[int], *, touch: float
) -> dict[int, int]:
    """What each small piece joins: the leaf its points touch most, the stem (-2), or nothing (-1).

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The plant points (leaves and stem), any unit.
    leaf_id : (N,) ndarray of int
        Leaf of each point (-1: none).
    stem : (N,) ndarray of bool
        Stem points.
    pieces : list of int
        Leaf ids to absorb (:func:`small_pieces`).
    touch : float
        Distance within which points touch (a few point spacings), unit of `points`.

    Returns
    -------
    dict of int to int
        For each piece: the leaf id it joins, -2 for the stem, -1 for none.

    Examples
    --------
    >>> pts = np.c_[np.arange(12) * 0.01, np.zeros(12), np.zeros(12)]
    >>> lid = np.array([0] * 10 + [1] * 2)
    >>> absorb_pieces(pts, lid, np.zeros(12, bool), [1], touch=0.015)
    {1: 0}
    """
    pts = as_points(points)
    lid = np.asarray(leaf_id)
    stem = np.asarray(stem, dtype=bool)
    is_piece = np.isin(lid, pieces)
    other = np.flatnonzero(~is_piece & ((lid >= 0) | stem))
    out = {int(p): -1 for p in pieces}
    if not len(other):
        return out
    tree = cKDTree(pts[other])
    # each piece's rows, ascending, from one stable sort of the ids (not a scan of every row per piece)
    by_id = np.argsort(lid, kind="stable")
    sorted_id = lid[by_id]
    for p in pieces:
        rows = by_id[np.searchsorted(sorted_id, p, side="left") : np.searchsorted(sorted_id, p, side="right")]
        d, j = tree.query(pts[rows], distance_upper_bound=touch)
        hit = other[j[np.isfinite(d)]]
        if not len(hit):
            continue
        labels = np.where(stem[hit] & (lid[hit] < 0), -2, lid[hit])
        vals, counts = np.unique(labels, return_counts=True)
        out[int(p)] = int(vals[np.argmax(counts)])
    return out


def surrounds(points: np.ndarray, centre: np.ndarray, up: np.ndarray) -> bool:
    """Whether ``points`` lie all around ``centre`` across ``up``: it is inside their convex hull in plan.

    A pot or a soil disc lies all around the stem standing in it; a leaf reaches out to one side
    of the stem it grows from. Fewer than three points, or points on one line in plan, surround
    nothing.

    Examples
    --------
    >>> a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> ring = np.c_[0.1 * np.cos(a), 0.1 * np.sin(a), np.zeros(12)]
    >>> up = np.array([0.0, 0.0, 1.0])
    >>> surrounds(ring, np.array([0.0, 0.0, 0.3]), up), surrounds(ring + [0.2, 0, 0], np.zeros(3), up)
    (True, False)
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = as_points(points)
    q = (pts - np.asarray(centre, float)) @ plane_basis(up).T  # in plan, the centre at the origin
    if len(q) < 3:
        return False
    try:
        hull = ConvexHull(q)
    except QhullError:  # all in a line
        return False
    # inside: every facet's plane equation (normal . x + offset <= 0) holds at the origin
    return bool(np.all(hull.equations[:, 2] <= 0.0))
