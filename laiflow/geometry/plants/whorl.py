"""The whorl: what stands in a plant's stem column above the base of its highest leaf.

A maize stalk ends at the collar of its highest unfolded leaf; above it the column is
the whorl, the rolled and cupped young leaves that have not yet opened (the tassel,
later). Segmentation follows midribs that leave the column, so a rolled leaf that stays
in it is labelled stem: its area is lost, the plant's leaf count is short, and the
"stem" comes out too tall. Here the stem points of a plant above the base of its
highest leaf are taken for whorl leaves: each connected piece of them large enough to be
a leaf of that plant (:data:`~laiflow.geometry.plants.pieces.MIN_LEAF_SHARE` of its
median leaf, the same bar every leaf passes) becomes one leaf, flagged ``whorl``; smaller
pieces (the stem's own tip, a few centimetres above the top collar on the tune scenes)
stay stem.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from laiflow.geometry._core.checks import as_points
from laiflow.geometry.plants.pieces import MIN_LEAF_SHARE

__all__ = ["BASE_SHARE", "column_leaves", "leaf_base_heights", "whorl_pieces"]

#: Share of a leaf's points nearest the stem axis whose median height is the leaf's base: 0.05.
#: The collar is where the blade meets the stem, the part of the blade nearest the axis; a
#: hanging leaf's tip lies below its base and far from the axis, so neither its lowest point
#: nor its mean height is the base. 5 % of a leaf of 300-3 000 points is 15-150 points:
#: enough for a median, few enough to stay within a leaf width of the collar. Not tuned.
BASE_SHARE = 0.05


def _horizontal(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    return points - np.outer(points @ up, up)


def leaf_base_heights(points: np.ndarray, heights: np.ndarray, leaf: np.ndarray, axis: np.ndarray, up: np.ndarray):
    """Height of each leaf's base: the median height of its points nearest the stem axis.

    Parameters
    ----------
    points : (N, 3) float
        Metric points of the plant's leaves.
    heights : (N,) float
        Their heights above the soil.
    leaf : (N,) int
        Their leaf ids.
    axis : (3,) float
        A point of the stem axis (only its part across ``up`` is used).
    up : (3,) float
        Unit up vector.

    Returns
    -------
    dict of int to float
        Base height of each leaf id.

    Examples
    --------
    >>> pts = np.array([[0.01, 0, 0.30], [0.2, 0, 0.35], [0.4, 0, 0.2]])
    >>> leaf_base_heights(pts, pts[:, 2], np.zeros(3, int), np.zeros(3), np.array([0, 0, 1.0]))
    {0: 0.3}
    """
    pts = as_points(points)
    up = np.asarray(up, float)
    r = np.linalg.norm(_horizontal(pts, up) - _horizontal(np.asarray(axis, float)[None], up), axis=1)
    out = {}
    for lid in np.unique(leaf):
        m = np.flatnonzero(leaf == lid)
        k = max(1, int(np.ceil(BASE_SHARE * len(m))))
        near = m[np.argsort(r[m], kind="stable")[:k]]
        out[int(lid)] = float(np.median(heights[near]))
    return out


def column_leaves(
    points: np.ndarray,
    heights: np.ndarray,
    leaf: np.ndarray,
    axis: np.ndarray,
    up: np.ndarray,
    bases: dict[int, float],
) -> set[int]:
    """Leaves that stand in the stem column: they rise above their base more than they reach from the axis.

    A leaf that has unfolded leaves the column: its blade reaches farther from the stem
    axis than it rises above its collar (it stands less than 45 degrees from the
    horizontal on average, or hangs). A rolled or cupped whorl leaf rises up the column.
    Such leaves do not end the stalk (their bases are whorl, not collars) and are flagged
    ``whorl`` with the pieces of :func:`whorl_pieces`.

    Examples
    --------
    >>> pts = np.array([[0.0, 0, 0.30], [0.01, 0, 0.40], [0.0, 0, 0.30], [0.3, 0, 0.35]])
    >>> up = np.array([0, 0, 1.0])
    >>> sorted(column_leaves(pts, pts[:, 2], np.array([0, 0, 1, 1]), np.zeros(3), up, {0: 0.3, 1: 0.3}))
    [0]
    """
    pts = as_points(points)
    up = np.asarray(up, float)
    r = np.linalg.norm(_horizontal(pts, up) - _horizontal(np.asarray(axis, float)[None], up), axis=1)
    out = set()
    for lid in np.unique(leaf):
        m = leaf == lid
        if float(np.max(heights[m])) - bases[int(lid)] > float(np.max(r[m])):
            out.add(int(lid))
    return out


def whorl_pieces(
    points: np.ndarray,
    heights: np.ndarray,
    is_stem: np.ndarray,
    leaf: np.ndarray,
    up: np.ndarray,
    *,
    touch: float,
    min_share: float = MIN_LEAF_SHARE,
) -> tuple[list[np.ndarray], set[int], dict[int, int]]:
    """Pieces of one plant's stem column above its highest leaf base that are large enough to be leaves.

    The highest leaf base is that of the plant's highest leaf that left the column; the
    leaves still in it (:func:`column_leaves`) are whorl leaves themselves.

    Parameters
    ----------
    points : (N, 3) float
        Metric points of one plant (its stem and its leaves).
    heights : (N,) float
        Their heights above the soil.
    is_stem : (N,) bool
        Stem points.
    leaf : (N,) int
        Leaf id of each point (-1 off leaves).
    up : (3,) float
        Unit up vector.
    touch : float
        Points closer than this (metres) are connected (a few point spacings).
    min_share : float
        Least points of a whorl leaf over the median points of the plant's leaves.

    Returns
    -------
    pieces : list of int arrays
        Row indices into ``points`` of each whorl leaf, largest first. Empty when the
        plant has no stem or no leaf, or nothing above its highest leaf base is large
        enough.
    column : set of int
        Ids of the plant's leaves that stand in the stem column (whorl leaves found by
        segmentation).
    stacked : dict of int to int
        Piece index -> id of the column leaf standing on top of it and touching it: the
        two are one rolled leaf cut across (segmentation followed its upper part only).
    """
    pts = as_points(points)
    heights = np.asarray(heights, float)
    is_stem = np.asarray(is_stem, bool)
    leaf = np.asarray(leaf)
    on_leaf = (leaf >= 0) & ~is_stem
    if not is_stem.any() or not on_leaf.any():
        return [], set(), {}
    up = np.asarray(up, float) / np.linalg.norm(up)
    stem = np.flatnonzero(is_stem)
    axis = np.median(_horizontal(pts[stem], up), axis=0)
    bases = leaf_base_heights(pts[on_leaf], heights[on_leaf], leaf[on_leaf], axis, up)
    erect = column_leaves(pts[on_leaf], heights[on_leaf], leaf[on_leaf], axis, up, bases)
    spread = [b for lid, b in bases.items() if lid not in erect]
    if not spread:
        return [], erect, {}
    top = max(spread)
    cand = stem[heights[stem] > top]
    sizes = np.unique(leaf[on_leaf], return_counts=True)[1]
    least = min_share * float(np.median(sizes))
    if len(cand) < max(least, 1):
        return [], erect, {}
    pairs = cKDTree(pts[cand]).query_pairs(touch, output_type="ndarray")
    n = len(cand)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    counts = np.bincount(comp)
    keep = [c for c in np.argsort(-counts, kind="stable") if counts[c] >= least]
    pieces = [cand[comp == c] for c in keep]
    return pieces, erect, _stacked(pts, heights, leaf, pieces, erect, bases, touch)


def _stacked(pts, heights, leaf, pieces, erect, bases, touch) -> dict[int, int]:
    """Column leaves standing on top of a piece (one rolled leaf cut across): piece index -> leaf id.

    A column leaf whose base lies at the piece's top (within ``touch``) and touches it
    continues it up the column; one beside it (a cupped leaf around a rolled one) does not.
    """
    out: dict[int, int] = {}
    taken: set[int] = set()
    for i, piece in enumerate(pieces):
        top = float(np.max(heights[piece]))
        tree = cKDTree(pts[piece])
        for lid in sorted(erect - taken):
            if bases[lid] < top - touch:
                continue
            d, _ = tree.query(pts[leaf == lid], distance_upper_bound=touch)
            if np.isfinite(d).any():
                out[i] = lid
                taken.add(lid)
                break
    return out
