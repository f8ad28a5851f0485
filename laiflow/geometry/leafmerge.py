"""Post-merging of leaf fragments whose midribs continue each other smoothly.

SKF ends a trajectory where the skeleton stops being smooth. Where another
leaf crosses, or a hole or fold breaks the level sets, one leaf then comes out
as two pieces: a tip piece and a base piece, their midribs lying end to end
and in line, separated by at most the width of the crossing leaf.

:func:`merge_fragments` joins such pieces. Fragment ``Y`` continues fragment
``X`` when

* ``X``'s outer end (the end farther from the root along the surface,
  by geodesic distance) and ``Y``'s inner end are at most ``max_gap`` node
  spacings apart;
* the midrib directions at those ends agree within ``max_turn`` degrees and
  ``Y``'s end lies ahead of ``X``'s end, within ``max_offset`` node spacings
  of the line ``X``'s midrib is heading along.

The geodesic condition keeps two leaves that leave one junction in opposite
directions (both inner ends meet there) from merging: along one leaf the
geodesic distance from the root grows from base to tip.
"""

from __future__ import annotations

import logging

import numpy as np

__all__ = ["merge_fragments"]

logger = logging.getLogger(__name__)


def _end_frame(mid: np.ndarray, at_first: bool, k: int) -> tuple[np.ndarray, np.ndarray]:
    """End point of a midrib (K, 3) and the unit direction pointing out of it there."""
    q = mid if at_first else mid[::-1]
    inner = q[min(k, len(q) - 1)]
    t = q[0] - inner
    n = float(np.linalg.norm(t))
    return q[0], (t / n if n > 0 else t)


def merge_fragments(
    points: np.ndarray,
    leaf: np.ndarray,
    midribs: list[np.ndarray],
    geodesic: np.ndarray,
    *,
    node_spacing: float,
    max_gap: float = 4.0,
    max_turn: float = 40.0,
    max_offset: float = 1.5,
    lookback: int = 3,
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
    max_gap : float
        Largest distance between the joined ends, node spacings.
    max_turn : float
        Largest angle between the two midrib directions, degrees.
    max_offset : float
        Largest distance of the second end from the line the first is heading
        along, node spacings.
    lookback : int
        Midrib points back from an end that give its direction.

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
    """
    lab = np.asarray(leaf, dtype=np.int64).copy()
    n_leaf = len(midribs)
    if n_leaf < 2:
        return lab, [np.asarray(m, dtype=np.float64).reshape(-1, 3) for m in midribs], np.arange(n_leaf)
    ns = float(node_spacing)
    # orient every midrib inner (root side) end first, by the geodesic distance of the points near each end
    ends: list[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None] = []
    oriented: list[np.ndarray] = []
    sel_all = lab >= 0
    order = np.argsort(lab[sel_all], kind="stable")
    rows = np.flatnonzero(sel_all)[order]
    starts = np.searchsorted(lab[rows], np.arange(n_leaf + 1))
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
        ends.append((_end_frame(mid, True, lookback), _end_frame(mid, False, lookback)))
    cos_turn = np.cos(np.deg2rad(max_turn))
    cands = []
    for x in range(n_leaf):
        end_x = ends[x]
        if end_x is None:
            continue
        ex, tx = end_x[1]  # outer end of x, heading out
        for y in range(n_leaf):
            end_y = ends[y]
            if y == x or end_y is None:
                continue
            ey, ty = end_y[0]  # inner end of y, heading back towards the root
            v = ey - ex
            gap = float(np.linalg.norm(v))
            if gap > max_gap * ns or float(tx @ -ty) < cos_turn:
                continue
            ahead = float(v @ tx)
            lateral = float(np.linalg.norm(v - ahead * tx))
            if ahead < -ns or lateral > max_offset * ns:
                continue
            cands.append((gap / ns + (1.0 - float(tx @ -ty)), x, y))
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

    nxt: dict[int, int] = {}
    for _, x, y in cands:
        if x in used_out or y in used_in or find(x) == find(y):
            continue
        used_out.add(x)
        used_in.add(y)
        nxt[x] = y
        parent[find(y)] = find(x)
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
