"""Post-merging of leaf fragments whose midribs continue each other smoothly (beyond the paper).

SKF ends a trajectory where the skeleton stops being smooth. Where another
leaf crosses, or a hole or fold breaks the level sets, one leaf then comes out
as two pieces: a tip piece and a base piece, their midribs lying end to end
and in line, separated by at most the width of the crossing leaf.

:func:`merge_fragments` joins such pieces. Fragment ``Y`` continues fragment
``X`` when

* ``X``'s outer end (the end farther from the root along the surface,
  by geodesic distance) and ``Y``'s inner end are at most ``max_gap`` node
  spacings or ``gap_widths`` leaf half-widths apart, whichever is larger (the
  gap is a crossing leaf, about as wide as the leaf it cuts, or a hole). Where
  another leaf lies across the gap, its half-width counts when it is the wider
  (up to twice the pieces'): a broad leaf crossing a narrow one at an angle
  cuts out more than six of the narrow leaf's half-widths;
* the midrib directions at those ends agree within ``max_turn`` degrees and
  ``Y``'s end lies ahead of ``X``'s end (no more than one node spacing or
  ``overlap_widths`` half-widths behind it: pieces either side of a hole, or
  cut where a crossing leaf swallowed a few nodes, overlap; or any distance
  behind it where the two midribs lie on each other, within ``together_widths``
  half-widths: two trajectories that followed the same leaf for a stretch,
  one from its base past where the other, from its tip, stopped), within
  ``max_offset`` node spacings or ``offset_widths`` half-widths of the
  wider piece (whichever is larger) of the line ``X``'s midrib is heading along.

Where the leaf runs on between the two pieces, the limits on the gap and on
the distance from the heading stretch by ``filled_widths`` (1.4). Where a leaf
crosses another, the share-out gives the cut leaf's points there to the
crossing leaf, so its pieces end farther apart than a hole would leave them,
and on a curving leaf the next piece lies farther off the straight heading.
The straight chord between the two ends then stays on the cloud: no probe on
it (every quarter node spacing) is more than ``filled_void`` (0.4) node
spacings from a point. Between two different leaves it crosses air somewhere
(the chords' voids were measured over the candidate pairs of synthetic scenes,
``docs/method.md``, SKF). The stretch is only granted with a filled chord: a
real hole empties it, so the hole case keeps the plain limits.

Widths make the rule independent of the point density: the skeleton's node
spacing follows the point spacing, a leaf's width does not.

The geodesic condition keeps two leaves that leave one junction in opposite
directions (both inner ends meet there) from merging: along one leaf the
geodesic distance from the root grows from base to tip.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["merge_fragments", "pairs_within_reach"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class _End:
    """One end of a fragment: position (3,), outward unit direction (3,), half-width (input unit)."""

    point: np.ndarray
    direction: np.ndarray
    half_width: float


def _end_frame(mid: np.ndarray, at_first: bool, k: int) -> tuple[np.ndarray, np.ndarray]:
    """End point of a midrib (K, 3) and the unit direction pointing out of it there."""
    q = mid if at_first else mid[::-1]
    inner = q[min(k, len(q) - 1)]
    t = q[0] - inner
    n = float(np.linalg.norm(t))
    return q[0], (t / n if n > 0 else t)


def _half_width(p: np.ndarray, mid: np.ndarray, step: float) -> float:
    """Half-width of a strip of points ``p`` (P, 3) around its midrib polyline ``mid`` (K, 3).

    The 90th percentile of the point distances from the polyline (resampled
    every ``step``), over 0.9: for points spread evenly across a strip of
    half-width ``h`` that quantile is ``0.9 h``.
    """
    seg = np.diff(mid, axis=0)
    length = np.linalg.norm(seg, axis=1)
    keep = length > 0
    if len(p) < 3 or not keep.any():
        return 0.0
    n = np.maximum(np.ceil(length[keep] / step).astype(np.int64), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    start = np.repeat(mid[:-1][keep], n, axis=0)
    dense = np.vstack([start + t[:, None] * np.repeat(seg[keep], n, axis=0), mid[-1:]])
    d, _ = cKDTree(dense).query(p, workers=-1)
    return float(np.quantile(d, 0.9) / 0.9)


def fragment_ends(
    points: np.ndarray,
    leaf: np.ndarray,
    midribs: list[np.ndarray],
    geodesic: np.ndarray,
    *,
    node_spacing: float,
    lookback: int = 3,
    half_widths: np.ndarray | None = None,
) -> tuple[list[np.ndarray], list[tuple[_End, _End] | None]]:
    """Orient every midrib inner (root side) end first; measure both ends.

    Returns the oriented midribs and, per leaf index, ``(inner end, outer end)``
    (directions pointing out of the fragment) or None for an empty or one-node
    fragment. ``half_widths`` (L,) gives each fragment's half-width; where it
    is not given (or not positive) it is measured on the points
    (:func:`_half_width`).
    """
    ns = float(node_spacing)
    n_leaf = len(midribs)
    ends: list[tuple[_End, _End] | None] = []
    oriented: list[np.ndarray] = []
    sel_all = leaf >= 0
    order = np.argsort(leaf[sel_all], kind="stable")
    rows = np.flatnonzero(sel_all)[order]
    starts = np.searchsorted(leaf[rows], np.arange(n_leaf + 1))
    for i, mid in enumerate(midribs):
        mid = np.asarray(mid, dtype=np.float64).reshape(-1, 3)
        mine = rows[starts[i] : starts[i + 1]]
        if len(mid) < 2 or len(mine) == 0:
            ends.append(None)
            oriented.append(mid)
            continue
        p = points[mine]
        g = geodesic[mine]
        near0 = np.linalg.norm(p - mid[0], axis=1) <= 1.5 * ns
        near1 = np.linalg.norm(p - mid[-1], axis=1) <= 1.5 * ns
        g0 = float(np.mean(g[near0])) if near0.any() else np.inf
        g1 = float(np.mean(g[near1])) if near1.any() else np.inf
        mid = mid if g0 <= g1 else mid[::-1]
        oriented.append(mid)
        h = float(half_widths[i]) if half_widths is not None and half_widths[i] > 0 else _half_width(p, mid, 0.25 * ns)
        pair = []
        for first in (True, False):
            e, t = _end_frame(mid, first, lookback)
            pair.append(_End(point=e, direction=t, half_width=h))
        ends.append((pair[0], pair[1]))
    return oriented, ends


def continuation(x_out: _End, y_in: _End) -> dict[str, float]:
    """Geometry of ``Y`` continuing ``X``: gap, cosine of the turn, distance ahead and across (input unit)."""
    v = y_in.point - x_out.point
    tx = x_out.direction
    ahead = float(v @ tx)
    return {
        "gap": float(np.linalg.norm(v)),
        "cos": float(tx @ -y_in.direction),
        "ahead": ahead,
        "lateral": float(np.linalg.norm(v - ahead * tx)),
        "half_width": max(x_out.half_width, y_in.half_width),
    }


def pairs_within_reach(
    ends: list[tuple[_End, _End] | None],
    *,
    cos_turn: float,
    gap_reach: float,
    gap_per_width: float,
    lateral_reach: float,
    lateral_per_width: float,
) -> list[list[int]]:
    """For every fragment ``x``, the fragments ``y`` (ascending) that :func:`merge_fragments` may join after it.

    A necessary condition only, all pairs at once: the turn within ``cos_turn``, the gap within
    ``max(gap_reach, gap_per_width h)`` and the distance across within
    ``max(lateral_reach, lateral_per_width h)`` (``h`` the wider fragment's half-width), each with
    a margin of rounding. Every pair it drops fails :func:`continuation`'s limits in the loop,
    which then tests only the pairs kept (the same pairs pass, in the same order): the loop over
    all pairs cost 2 M calls of :func:`continuation` on a 200-plant plot.
    """
    live = [i for i, e in enumerate(ends) if e is not None]
    out: list[list[int]] = [[] for _ in ends]
    if not live:
        return out
    idx = np.array(live, dtype=np.int64)
    p_out = np.array([ends[i][1].point for i in live], dtype=np.float64)  # type: ignore[index]
    t_out = np.array([ends[i][1].direction for i in live], dtype=np.float64)  # type: ignore[index]
    p_in = np.array([ends[i][0].point for i in live], dtype=np.float64)  # type: ignore[index]
    t_in = np.array([ends[i][0].direction for i in live], dtype=np.float64)  # type: ignore[index]
    hw = np.array([max(ends[i][0].half_width, ends[i][1].half_width) for i in live], dtype=np.float64)  # type: ignore[index]
    slack = 1e-9
    for a, x in enumerate(live):
        v = p_in - p_out[a]
        cos = -(t_in @ t_out[a])
        ahead = v @ t_out[a]
        gap = np.sqrt(np.einsum("ij,ij->i", v, v))
        side = v - ahead[:, None] * t_out[a]
        lateral = np.sqrt(np.einsum("ij,ij->i", side, side))
        h = np.maximum(hw[a], hw)
        scale = 1.0 + slack
        ok = (
            (cos >= cos_turn - slack)
            & (gap <= np.maximum(gap_reach, gap_per_width * h) * scale + slack * gap_reach)
            & (lateral <= np.maximum(lateral_reach, lateral_per_width * h) * scale + slack * lateral_reach)
        )
        out[x] = idx[ok].tolist()
    return out


def _polyline_distance(q: np.ndarray, mid: np.ndarray) -> np.ndarray:
    """Distance of every point of ``q`` (P, 3) from the polyline ``mid`` (K, 3)."""
    a, b = mid[:-1], mid[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    t = np.clip(np.einsum("pij,ij->pi", q[:, None, :] - a[None], ab) / L2, 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(q[:, None, :] - foot, axis=2).min(axis=1)


def _run_together(mid_x: np.ndarray, mid_y: np.ndarray, x_out: _End, ns: float, tol: float) -> bool:
    """Whether ``Y``'s midrib, where it lies behind ``X``'s outer end, runs along ``X``'s midrib.

    Two SKF trajectories can follow one leaf for a stretch, one from the base
    past where the other, from the tip, stopped: their midribs then overlap
    lying on each other (within ``tol``, median), which two leaves never do.
    """
    if len(mid_x) < 2 or len(mid_y) < 2:
        return False
    behind = mid_y[(mid_y - x_out.point) @ x_out.direction <= 0]
    if len(behind) < 2:
        return False
    return bool(np.median(_polyline_distance(behind, mid_x)) <= max(tol, 0.5 * ns))


def _chord_void(tree: cKDTree, a: np.ndarray, b: np.ndarray, ns: float) -> float:
    """Widest empty stretch along the straight chord from ``a`` to ``b``, in node spacings.

    The largest distance from a probe on the chord (every quarter node spacing)
    to the nearest point of the cluster. One leaf's midrib runs on its own
    surface across the gap (under the crossing leaf there, or through it), so
    the chord between two of its pieces stays on points; between two leaves it
    leaves them somewhere.
    """
    k = max(2, int(np.ceil(float(np.linalg.norm(b - a)) / (0.25 * ns))) + 1)
    d, _ = tree.query(a + np.linspace(0.0, 1.0, k)[:, None] * (b - a))
    return float(d.max()) / ns


#: Points (about) a cluster is thinned to for finding the leaf across a gap.
CROSSING_SAMPLE = 20_000


def _crossing_half_width(
    tree: cKDTree,
    lab: np.ndarray,
    ends: list[tuple[_End, _End] | None],
    a: np.ndarray,
    b: np.ndarray,
    h: float,
    pair: tuple[int, int],
) -> float:
    """Half-width of the leaf lying across the gap from ``a`` to ``b`` (0 when none).

    The fragment (other than the ``pair`` itself) holding most points within
    1.5 ``h`` of the gap's middle half: the leaf that cut the two pieces apart.
    ``tree`` holds the points (or a regular subsample of them) and ``lab`` their fragments.
    """
    probes = a + np.array([0.25, 0.5, 0.75])[:, None] * (b - a)
    near = np.unique(np.concatenate([np.asarray(q, dtype=np.int64) for q in tree.query_ball_point(probes, 1.5 * h)]))
    z = lab[near]
    z = z[(z >= 0) & (z != pair[0]) & (z != pair[1])]
    if len(z) == 0:
        return 0.0
    e = ends[int(np.bincount(z).argmax())]
    return e[0].half_width if e is not None else 0.0


def merge_fragments(
    points: np.ndarray,
    leaf: np.ndarray,
    midribs: list[np.ndarray],
    geodesic: np.ndarray,
    *,
    node_spacing: float,
    half_widths: np.ndarray | None = None,
    max_gap: float = 4.0,
    gap_widths: float = 6.0,
    max_turn: float = 40.0,
    max_offset: float = 1.5,
    offset_widths: float = 2.5,
    overlap_widths: float = 2.0,
    together_widths: float = 1.5,
    filled_widths: float = 1.4,
    filled_void: float = 0.4,
    lookback: int = 3,
    max_lengths: np.ndarray | None = None,
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Join leaf fragments whose midribs continue each other (see the module docstring).

    Parameters
    ----------
    points : (N, 3) ndarray of float
        Points of one cluster (input unit).
    leaf : (N,) ndarray of int
        Leaf index per point, -1 for none; indices refer to ``midribs``.
    midribs : list of (K, 3) ndarray of float
        Midrib polyline of every leaf index (either orientation).
    geodesic : (N,) ndarray of float
        Geodesic distance of every point from its root (the skeleton's).
    node_spacing : float
        Skeleton node spacing (input unit); ``max_gap`` and ``max_offset`` are in it.
    half_widths : (L,) array_like of float, optional
        Half-width of every fragment (input unit), e.g. the median radius of
        its skeleton nodes; default: measured on its points around its midrib.
    max_gap : float
        Largest distance between the joined ends, node spacings ...
    gap_widths : float
        ... or half-widths of the wider fragment, whichever is larger (the
        gap is the crossing leaf, about as wide as the leaf it cuts, seen
        at an angle); of the leaf lying across the gap where that is wider
        (at most twice the fragment's).
    max_turn : float
        Largest angle between the two midrib directions, degrees.
    max_offset : float
        Largest distance of the second end from the line the first is heading
        along, node spacings ...
    offset_widths : float
        ... or half-widths of the wider fragment, whichever is larger.
    overlap_widths : float
        How far ``Y``'s end may lie behind ``X``'s (pieces either side of a
        hole overlap), half-widths of the wider fragment (at least one node
        spacing) ...
    together_widths : float
        ... or any distance, where ``Y``'s midrib runs along ``X``'s there (median
        distance within this many half-widths, at least half a node spacing): two
        SKF trajectories that followed one leaf for a stretch.
    filled_widths : float
        Factor on the gap and offset limits (after the crossing allowance) for
        pairs whose straight chord stays on points, within ...
    filled_void : float
        ... this many node spacings of a point all along (the leaf runs on
        between the pieces). ``filled_widths=1`` turns the stretch off.
    lookback : int
        Midrib points back from an end that give its direction.
    max_lengths : (L,) array_like of float, optional
        Longest leaf each fragment may be part of (input unit), e.g. a multiple of its
        plant's height: a join is not made when the joined midribs (and the gaps between
        them) would be longer than the largest of their fragments' limits.

    Returns
    -------
    leaf : (N,) ndarray of int64
        Relabelled (merged fragments share the lowest index of the group;
        unused indices disappear, indices are renumbered 0..L-1 in order).
    midribs : list of (K, 3) ndarray of float
        One per new index, ordered outer end (tip) first; a merged midrib is
        the fragments' polylines joined in geodesic order.
    remap : (L_in,) ndarray of int64
        New index of every input leaf index.

    Notes
    -----
    The defaults were measured on synthetic and Label3DMaize clouds (``docs/method.md``, SKF).

    Examples
    --------
    A 30 cm strip cut in two pieces by a 2 cm gap, their midribs end to end:

    >>> x, y = np.meshgrid(np.arange(0, 0.3, 0.005), np.arange(0, 0.03, 0.005))
    >>> strip = np.c_[x.ravel(), y.ravel(), 0.2 * x.ravel()]
    >>> leaf = np.where(strip[:, 0] < 0.14, 0, np.where(strip[:, 0] > 0.16, 1, -1))
    >>> s0, s1 = np.linspace(0, 0.135, 6), np.linspace(0.165, 0.295, 6)
    >>> mids = [np.c_[s, np.full(6, 0.0125), 0.2 * s] for s in (s0, s1)]
    >>> lab, merged, remap = merge_fragments(strip, leaf, mids, strip[:, 0], node_spacing=0.025)
    >>> len(merged), remap.tolist()
    (1, [0, 0])
    """
    lab = np.asarray(leaf, dtype=np.int64).copy()
    n_leaf = len(midribs)
    if n_leaf < 2:
        return lab, [np.asarray(m, dtype=np.float64).reshape(-1, 3) for m in midribs], np.arange(n_leaf)
    ns = float(node_spacing)
    hw = None if half_widths is None else np.asarray(half_widths, dtype=np.float64).reshape(n_leaf)
    oriented, ends = fragment_ends(points, lab, midribs, geodesic, node_spacing=ns, lookback=lookback, half_widths=hw)
    cos_turn = np.cos(np.deg2rad(max_turn))
    tree: cKDTree | None = None
    tree_lab = lab
    full: cKDTree | None = None

    def full_tree() -> cKDTree:
        nonlocal full
        if full is None:
            full = cKDTree(points, balanced_tree=False)
        return full

    cands = []
    maybe = pairs_within_reach(
        ends,
        cos_turn=cos_turn,
        gap_reach=max(1.0, filled_widths) * max(max_gap * ns, 0.0),
        gap_per_width=max(1.0, filled_widths) * 2.0 * gap_widths,
        lateral_reach=max(1.0, filled_widths) * max(max_offset * ns, 0.0),
        lateral_per_width=max(1.0, filled_widths) * offset_widths,
    )
    for x in range(n_leaf):
        end_x = ends[x]
        if end_x is None:
            continue
        for y in maybe[x]:
            end_y = ends[y]
            if y == x or end_y is None:
                continue
            f = continuation(end_x[1], end_y[0])
            h = f["half_width"]
            if f["cos"] < cos_turn:
                continue
            gap_limit = max(max_gap * ns, gap_widths * h)
            if f["gap"] > gap_limit:
                # the gap may be a crossing leaf wider than the cut one: measure it (at most 2 h)
                if f["gap"] > filled_widths * max(max_gap * ns, 2.0 * gap_widths * h):
                    continue
                if tree is None:
                    # which fragment lies across a gap is a majority of the points there:
                    # every k-th point of a dense cluster answers it (the tree costs ~20 k points)
                    every = max(1, len(points) // CROSSING_SAMPLE)
                    tree, tree_lab = (full_tree(), lab) if every == 1 else (cKDTree(points[::every]), lab[::every])
                hz = _crossing_half_width(tree, tree_lab, ends, end_x[1].point, end_y[0].point, h, (x, y))
                gap_limit = max(max_gap * ns, gap_widths * max(h, min(hz, 2.0 * h)))
            lateral_limit = max(max_offset * ns, offset_widths * h)
            within = f["gap"] <= gap_limit and f["lateral"] <= lateral_limit
            if not within and (f["gap"] > filled_widths * gap_limit or f["lateral"] > filled_widths * lateral_limit):
                continue
            if f["ahead"] < -max(ns, overlap_widths * h) and not _run_together(
                oriented[x], oriented[y], end_x[1], ns, together_widths * h
            ):
                continue
            if not within:
                # past the limits by at most filled_widths: only where the chord between the
                # ends stays on points (the leaf runs on there, given to the leaf crossing it)
                if _chord_void(full_tree(), end_x[1].point, end_y[0].point, ns) > filled_void:
                    continue
            cands.append((f["gap"] / ns + (1.0 - f["cos"]), x, y, f["gap"]))
    if not cands:
        return lab, [m[::-1] for m in oriented], np.arange(n_leaf)
    cands.sort()
    used_out, used_in = set(), set()
    parent = list(range(n_leaf))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    # each group's midrib length (gaps included) and the longest it may grow to
    length = [float(np.linalg.norm(np.diff(m, axis=0), axis=1).sum()) if len(m) > 1 else 0.0 for m in oriented]
    limit = [np.inf] * n_leaf if max_lengths is None else np.asarray(max_lengths, dtype=np.float64).tolist()
    nxt: dict[int, int] = {}
    for _, x, y, gap in cands:
        if x in used_out or y in used_in:
            continue
        rx, ry = find(x), find(y)
        if rx == ry:
            continue
        if length[rx] + length[ry] + gap > max(limit[rx], limit[ry]):
            continue  # longer than a leaf of either plant can be: two leaves end to end
        length[rx] += length[ry] + gap
        limit[rx] = max(limit[rx], limit[ry])
        used_out.add(x)
        used_in.add(y)
        nxt[x] = y
        parent[ry] = rx
    groups: dict[int, list[int]] = {}
    for i in range(n_leaf):
        groups.setdefault(find(i), []).append(i)
    heads = {i for i in range(n_leaf)} - set(nxt.values())
    remap = np.arange(n_leaf)
    new_mid: list[np.ndarray] = []
    for root in sorted(groups, key=lambda r: min(groups[r])):
        head = next(i for i in groups[root] if i in heads)
        chain = [head]
        while chain[-1] in nxt:
            chain.append(nxt[chain[-1]])
        remap[groups[root]] = len(new_mid)
        new_mid.append(np.concatenate([oriented[i] for i in chain])[::-1])
    ok = lab >= 0
    lab[ok] = remap[lab[ok]]
    logger.debug("merge_fragments: %d leaves -> %d", n_leaf, len(new_mid))
    return lab, new_mid, remap
