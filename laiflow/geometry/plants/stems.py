"""Stems: where plants stand, and which plant owns each leaf (beyond the paper, which counts leaves only).

* :func:`find_stems` finds stem columns in horizontal slabs of the plant
  points: 2D clusters of a slab that are compact (narrower than
  ``max_diameter``) and round (not the thin section of a leaf), linked
  upward through consecutive slabs while they stay above each other. A chain
  rising at least ``min_length`` is a stem; its base is the lowest section,
  dropped onto the soil plane. A plant whose stem base is hidden still gives
  a chain higher up: its base is then the lowest point of that column. A
  chain tilted more than ``max_tilt`` is a sloping leaf, unless its bottom
  is a straight column (the stem, its chain running on up a slanting leaf
  where the stem's own sections are hidden): that column is kept.
* :func:`assign_plants` gives every point the plant whose stem base is
  nearest along the neighbourhood graph; a leaf goes, whole, to the plant
  its attachment (the leaf's points nearest to any base along the graph) is
  connected to, so leaves touching across rows do not merge plants.

The trunk a skeleton's SKF does not enter is :mod:`laiflow.geometry.segment.trunk`. The
measurements behind the stem tests are in ``docs/method.md`` (Plants).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from laiflow.errors import UsageError
from laiflow.geometry._core.checks import as_points, check_up
from laiflow.geometry._core.graph import geodesic_from, graph_components, neighbourhood_graph, pair_components
from laiflow.geometry._core.spacing import point_spacing
from laiflow.geometry._core.thinning import thin_to_budget

__all__ = [
    "ALONG_WEIGHT",
    "BASE_HEADING_NODES",
    "RejectedColumn",
    "Slabs",
    "Stem",
    "assign_plants",
    "find_stems",
    "section_core",
    "stem_behind_base",
    "stems_in_cluster",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Stem:
    """One plant's stem.

    Attributes
    ----------
    base : (3,) ndarray of float
        Foot of the stem on the soil plane (input unit, metres in the pipeline).
    foot : (3,) ndarray of float
        Centre of the lowest detected stem section (on the plant points).
    axis : (3,) ndarray of float
        Unit direction of the stem, pointing away from the soil.
    height : float
        Height above the soil of the top of the detected stem column.
    radius : float
        Mean radius of the stem sections.
    """

    base: np.ndarray
    foot: np.ndarray
    axis: np.ndarray
    height: float
    radius: float


@dataclass(frozen=True)
class RejectedColumn:
    """A column of stem sections that :func:`find_stems` did not take for a stem.

    Attributes
    ----------
    base : (3,) ndarray of float
        Its foot dropped onto the soil plane (input unit).
    why : str
        The rule that rejected it, in words.
    """

    base: np.ndarray
    why: str


def _slab_sections(xy: np.ndarray, link: float, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """2D clusters of one slab: (n_sec,) ids per point and counts."""
    n = len(xy)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    pairs = cKDTree(xy).query_pairs(link, output_type="ndarray")
    _, lab = pair_components(n, pairs)
    return lab, np.bincount(lab)


def find_stems(
    points: np.ndarray,
    *,
    up: np.ndarray,
    offset: float,
    spacing: float,
    max_diameter: float = 0.06,
    min_length: float = 0.05,
    search_height: float = 0.4,
    slab: float | None = None,
    min_roundness: float = 0.15,
    min_separation: float | None = None,
    max_tilt: float = 30.0,
    max_foot_rise: float = 0.04,
    rejected: list[RejectedColumn] | None = None,
) -> list[Stem]:
    """Find plant stems standing on the soil.

    Parameters
    ----------
    points : (N, 3) ndarray of float, metres
        Plant points (ground and noise removed).
    up : (3,) array_like of float
        Unit soil normal pointing to the plants.
    offset : float
        Plane offset: height = ``points @ up + offset`` (metres).
    spacing : float
        Point spacing, metres.
    max_diameter : float
        Widest stem section, metres.
    min_length : float
        Shortest stem column, metres.
    max_foot_rise : float
        Stems stand on the soil, metres: when three or more are found, one whose
        foot is more than this above the median foot and whose column rises less
        than ``2 * min_length``, or no more than its foot stands above the median
        foot, is an upright piece of leaf between plants (where two leaves cross),
        not a stem: a stem hidden at its base by its leaves rises above where it
        shows more than it is hidden.

    search_height : float
        Stems are searched below this height above the soil, metres.
    slab : float, optional
        Slab thickness, metres; default ``max(3 * spacing, max_diameter / 6)``.
    min_roundness : float
        Smallest ratio of the minor to the major 2D eigenvalue of a stem section.
    min_separation : float, optional
        Stems closer than this (horizontally) are one; default ``max_diameter``.
    max_tilt : float
        Largest angle between a stem's axis and ``up``, degrees. A tilted
        chain whose straight bottom column (:func:`_straight_prefix`) rises
        ``2 * min_length`` and stands within it is a stem there, where no
        other stem stands or only ones whose feet are ``max_foot_rise``
        higher (a piece of leaf up the same plant).
    rejected : list, optional
        Filled with a :class:`RejectedColumn` for every column standing on the soil (its
        foot within ``max_foot_rise`` of the kept stems' median foot) that a rule dropped,
        where no stem was kept within the separation.

    Returns
    -------
    list of Stem
        Ordered by base position along the first horizontal axis, then the second.
        A column that would be shorter than ``min_length`` had it started at another
        stem's foot does not stand on the same soil (a strip of a pot's inner wall up
        to its rim, a clod): it is dropped, and yields to a stem beside it within the
        separation.

    Examples
    --------
    Two stems of 1 cm radius, 30 cm tall and 30 cm apart, standing on the plane z = 0:

    >>> a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24, endpoint=False), np.arange(0, 0.3, 0.004))
    >>> stem = np.c_[0.01 * np.cos(a.ravel()), 0.01 * np.sin(a.ravel()), z.ravel()]
    >>> stems = find_stems(np.vstack([stem, stem + [0.3, 0, 0]]), up=np.array([0, 0, 1.0]), offset=0.0, spacing=0.003)
    >>> sorted(round(float(s.base[0]), 3) + 0.0 for s in stems), round(stems[0].radius, 3)
    ([0.0, 0.3], 0.01)
    """
    pts = as_points(points)
    u = check_up(up)
    for name, v in (("spacing", spacing), ("max_diameter", max_diameter), ("min_length", min_length)):
        if not (np.isfinite(v) and v > 0):
            raise UsageError(f"{name} must be positive, got {v}")
    h = pts @ u + float(offset)
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    xy = np.stack([pts @ e1, pts @ e2], axis=1)
    dz = float(slab) if slab else max(3.0 * spacing, max_diameter / 6.0)
    sep = float(min_separation) if min_separation else max_diameter
    low = h < search_height
    if not low.any():
        return []
    h0 = float(h[low].min())
    level = np.floor((h - h0) / dz).astype(np.int64)
    slabs = Slabs(level, low, xy)
    sections = []  # (level, centre xy (2,), radius, mean height)
    for lv in np.unique(level[low]):
        idx = slabs.rows(int(lv))
        lab, cnt = _slab_sections(xy[idx], 3.0 * spacing, 4)
        # each section's rows in ascending order, from one stable sort of the slab (not a scan per section)
        by_sec = idx[np.argsort(lab, kind="stable")]
        first = np.r_[0, np.cumsum(cnt)]
        for s in np.flatnonzero(cnt >= 5):
            rows = by_sec[first[s] : first[s + 1]]
            q = xy[rows]
            c = q.mean(axis=0)
            diam = 2.0 * float(np.linalg.norm(q - c, axis=1).max())
            if diam > max_diameter:
                # too wide: the stem ring with the bases of its leaves (or a noisy ring); its
                # core, the densest stem-wide disk, is tested instead (a leaf's core is a strip)
                core = section_core(q, radius=max_diameter / 2.0)
                rows, q = rows[core], q[core]
                if len(q) < 5:
                    continue
                c = q.mean(axis=0)
                # the ring's radius: the median distance (the disk's rim holds leaf bases and noise)
                diam = 2.0 * float(np.median(np.linalg.norm(q - c, axis=1)))
            ev = np.linalg.eigvalsh(np.cov((q - c).T))
            if diam <= max_diameter and ev[0] >= min_roundness * max(ev[1], 1e-30):
                sections.append((int(lv), c, diam / 2.0, float(h[rows].mean()), len(rows) < cnt[s]))
    # The columns of plain sections first (as before cores existed), then those the cores
    # (sections too wide for a stem, cut to their densest stem-wide disk) add: a core chain
    # yields to a plain one it clashes with, so cores only add stems the plain sections miss.
    plain = [sc for sc in sections if not sc[4]]
    chains = sorted(chain_sections(plain, link=max_diameter / 2.0), key=lambda c: c[0][3])
    if len(plain) < len(sections):
        chains += sorted(chain_sections(sections, link=max_diameter / 2.0), key=lambda c: c[0][3])
    stems: list[Stem] = []
    hz = np.stack([e1, e2], 1)

    def stem_of(ch: list, cen: np.ndarray, axis: np.ndarray) -> Stem:
        foot = cen[0]
        return Stem(
            base=foot - (foot @ u + float(offset)) * u,
            foot=foot,
            axis=axis,
            height=float(ch[-1][3]),
            radius=float(np.mean([c[2] for c in ch])),
        )

    rules = (float(max_foot_rise), float(min_length))
    rescued: list[Stem] = []
    dropped: list[tuple[Stem, str]] = []  # columns a rule rejected, reported through ``rejected``
    stem_xy = np.empty((len(chains), 2))  # feet of ``stems`` in plan, kept as they are found
    # a kept column's top (slab, centre in plan, radius), by its foot: a stem's foot stays when its
    # top is raised (``replace``), and unlike ``id`` it is never reused by another object
    tops: dict[bytes, tuple[int, np.ndarray, float]] = {}
    for ch in chains:
        ch = _cut_off_cores(ch, tol=3.0 * spacing)
        rise = ch[-1][3] - ch[0][3] + dz
        if rise < min_length:
            continue
        ch = extend_down(ch, xy, h, slabs)
        foot_xy = ch[0][1]
        cen = np.array([c[1][0] * e1 + c[1][1] * e2 + (c[3] - float(offset)) * u for c in ch])
        r_new = float(np.median([c[2] for c in ch]))
        keep = _straight_prefix(cen, tol=max(r_new, 3.0 * spacing))
        clash: list[int] = []
        if stems:
            gap = np.linalg.norm(stem_xy[: len(stems)] - foot_xy, axis=1)
            clash = np.flatnonzero(gap < sep).tolist()
            # A column beside this one (not under it) too short to be a stem had it started at
            # this one's foot is no stem this one must yield to: a strip of a pot's inner wall
            # below the soil this stem stands on. Any other stem within ``sep`` wins.
            yields = [
                i for i in clash if stems[i].height + dz >= ch[0][3] + min_length or gap[i] <= stems[i].radius + r_new
            ]
            # ... unless this one, standing as low, apart from the other at the foot and passing
            # beside its top (two columns, not one found twice), rises higher by a stem's shortest
            # length: of two columns on the same soil side by side, the stem is the one that goes
            # on up, a leaf base or a clod beside it ends low (the lower chain came first only
            # because the stem's own lowest sections were too wide, with its leaf bases, to start
            # a chain)
            top = ch[keep - 1][3]  # where its straight part ends: where it goes on up
            taller = all(
                top >= stems[i].height + min_length
                and ch[0][3] <= float(stems[i].foot @ u) + float(offset) + max_foot_rise
                and gap[i] > max(stems[i].radius, r_new)
                and _passes_beside(ch, tops.get(stems[i].foot.tobytes()), r_new)
                for i in yields
            )
            if yields and not taller:
                # The same column linked again from its foot (overlapping it in plan, its foot no
                # lower) whose straight upright part rises a slab or more above it: the stem seen
                # higher, where the first link ended at a section a leaf base widened. It raises
                # that stem's top (its foot, axis and radius stay).
                upright = _column_axis(cen[:keep], u) @ u >= np.cos(np.deg2rad(max_tilt))
                for i in clash:
                    same = (
                        gap[i] <= stems[i].radius + r_new and ch[0][3] <= float(stems[i].foot @ u) + float(offset) + dz
                    )
                    if upright and same and top >= stems[i].height + dz:
                        stems[i] = replace(stems[i], height=float(top))
                continue
        axis = _column_axis(cen, u)
        if axis @ u >= np.cos(np.deg2rad(max_tilt)):
            if clash:
                stems = [st for i, st in enumerate(stems) if i not in clash]
                stem_xy[: len(stems)] = np.array([st.foot @ hz for st in stems]).reshape(-1, 2)
            stems.append(stem_of(ch, cen, axis))
            stem_xy[len(stems) - 1] = stems[-1].foot @ hz
            tops[stems[-1].foot.tobytes()] = (ch[-1][0], ch[-1][1], r_new)
            continue
        if clash:
            continue
        # Tilted: a chain of small sections walking sideways (a sloping leaf), or a stem
        # whose own sections are hidden above a slanting leaf that leaves it (too wide to
        # pass), so that its chain runs on up the leaf. The straight column below is kept
        # aside when it is a clear stem (at least twice the shortest).
        if keep < len(ch) and ch[keep - 1][3] - ch[0][3] + dz >= 2.0 * min_length:
            axis = _column_axis(cen[:keep], u)
            if axis @ u >= np.cos(np.deg2rad(max_tilt)):
                rescued.append(stem_of(ch[:keep], cen[:keep], axis))
                continue
        tilt = float(np.degrees(np.arccos(np.clip(axis @ u, -1.0, 1.0))))
        dropped.append(
            (stem_of(ch, cen, axis), f"tilted {tilt:.0f} deg from up (more than max_tilt {max_tilt:g}): a sloping leaf")
        )
    # A kept-aside column is a stem where no other stands within ``sep``, or where those
    # that do stand with their feet ``max_foot_rise`` above its own (pieces of leaf
    # higher up the same plant, which the lower foot shows are not where it stands).
    for r in sorted(rescued, key=lambda s: float(s.foot @ u)):
        near = [i for i, s in enumerate(stems) if np.linalg.norm((r.foot - s.foot) @ hz) < sep]
        if all(float((stems[i].foot - r.foot) @ u) > max_foot_rise for i in near):
            stems = [s for i, s in enumerate(stems) if i not in near] + [r]
    if len(stems) >= 3:
        stems, gone = _drop_raised_feet(stems, up=u, offset=float(offset), ref=np.median, rules=rules)
        dropped += gone
    if len(stems) >= 2:
        # Plants stand on one soil: a column that would be too short for a stem had it started at
        # another stem's foot does not stand on that soil (a strip of a pot's inner wall, below
        # the soil the plant stands on, up to the rim; a clod)
        foot_h = np.array([float(s.foot @ u) + float(offset) for s in stems])
        ok = np.array(
            [s.height + dz >= foot_h[np.arange(len(stems)) != i].min() + min_length for i, s in enumerate(stems)]
        )
        if not ok.all():
            logger.debug("find_stems: dropped %d columns ending below another stem's foot", int((~ok).sum()))
        dropped += [(s, "it ends below another stem's foot (a pot's wall, a clod)") for s, k in zip(stems, ok) if not k]
        stems = [s for s, k in zip(stems, ok) if k]
    if len(stems) == 2:
        # Two columns on one soil: the lower foot is the soil's level (a leaf's tip hanging
        # down stops above it; a stem stands on it), the same test as the median of three
        stems, gone = _drop_raised_feet(stems, up=u, offset=float(offset), ref=np.min, rules=rules)
        dropped += gone
    if rejected is not None and dropped:
        rejected.extend(
            _rejections(
                dropped,
                stems,
                hz=hz,
                up=u,
                offset=float(offset),
                sep=sep,
                max_foot_rise=max_foot_rise,
            )
        )
    stems.sort(key=lambda s: (round(float(s.base @ e1), 9), round(float(s.base @ e2), 9)))
    logger.debug("find_stems: %d sections, %d chains, %d stems", len(sections), len(chains), len(stems))
    return stems


def _drop_raised_feet(
    stems: list[Stem], *, up: np.ndarray, offset: float, ref: Callable[[np.ndarray], float], rules: tuple[float, float]
) -> tuple[list[Stem], list[tuple[Stem, str]]]:
    """Stems whose foot stands ``max_foot_rise`` above ``ref`` of the feet and which rise little: leaf pieces.

    ``rules`` is ``(max_foot_rise, min_length)``. A stem hidden at its base by its
    leaves rises above where it shows more than it is hidden, and at least
    ``2 * min_length``; a piece of leaf standing upright (two leaves crossing, a
    leaf's tip hanging down) does not.
    """
    max_foot_rise, min_length = rules
    foot_h = np.array([float(s.foot @ up) + offset for s in stems])
    rise = np.array([s.height for s in stems]) - foot_h
    above = foot_h - float(ref(foot_h))
    keep = (above <= max_foot_rise) | ((rise >= 2.0 * min_length) & (rise > above))
    if not keep.all():
        logger.debug(
            "find_stems: dropped %d stems standing %s m above the others' feet",
            int((~keep).sum()),
            np.round(above[~keep], 3),
        )
    gone = [
        (
            s,
            f"its foot stands {100 * a:.1f} cm above the others' (more than max_foot_rise) and it rises "
            f"{100 * r:.1f} cm: a piece of leaf",
        )
        for s, k, a, r in zip(stems, keep, above, rise)
        if not k
    ]
    return [s for s, k in zip(stems, keep) if k], gone


def _rejections(
    dropped: list[tuple[Stem, str]],
    stems: list[Stem],
    *,
    hz: np.ndarray,
    up: np.ndarray,
    offset: float,
    sep: float,
    max_foot_rise: float,
) -> list[RejectedColumn]:
    """The dropped columns that may be plants: standing on the soil, no kept stem (or other report) within ``sep``."""
    feet = [float(s.foot @ up) + offset for s in stems]
    ref = float(np.median(feet)) if feet else min(float(s.foot @ up) + offset for s, _ in dropped)
    out: list[RejectedColumn] = []
    taken = [s.foot @ hz for s in stems]
    for s, why in sorted(dropped, key=lambda d: float(d[0].foot @ up)):
        foot_h = float(s.foot @ up) + offset
        if foot_h - ref > max_foot_rise:
            continue
        if any(np.linalg.norm(s.foot @ hz - t) < sep for t in taken):
            continue
        taken.append(s.foot @ hz)
        out.append(RejectedColumn(base=np.asarray(s.base, float), why=why))
    return out


def _passes_beside(ch: list, top: tuple[int, np.ndarray, float] | None, radius: float) -> bool:
    """Whether chain ``ch`` passes the top section ``top`` (slab, centre, radius) of another column beside it.

    True when ``ch`` has a section in that slab farther from the top's centre than the two
    radii: two columns. False when it runs through it (one column found twice, once from
    higher up and continued down) or has no section there.
    """
    if top is None:
        return False
    at = [c for c in ch if c[0] == top[0]]
    return bool(at) and float(np.linalg.norm(np.asarray(at[0][1]) - top[1])) > top[2] + radius


def _cut_off_cores(ch: list, *, tol: float, start: int = 3) -> list:
    """The chain ``ch`` up to its first core section (cut out of a wider one) that leaves its column.

    A core is the densest stem-wide disk of a wider section: on a stem, the stem's
    ring; where a leaf crosses above a column (or leaves it), a patch of that leaf,
    off the column's line. Above the first ``start`` sections, the chain ends at
    the first core whose centre lies farther than the column's median radius (at
    least ``tol``) from the line through the centres below it.
    """
    for k in range(start, len(ch)):
        if not (len(ch[k]) > 4 and ch[k][4]):
            continue
        below = np.array([[*c[1], c[3]] for c in ch[:k]])
        mu = below.mean(axis=0)
        d = np.linalg.svd(below - mu, full_matrices=False)[2][0]
        r = np.array([*ch[k][1], ch[k][3]]) - mu
        tol_k = max(float(np.median([c[2] for c in ch[:k]])), tol)
        if np.linalg.norm(r - (r @ d) * d) > tol_k:
            return ch[:k]
    return ch


def section_core(q: np.ndarray, *, radius: float, rounds: int = 5) -> np.ndarray:
    """Mask of the points of a 2D section within ``radius`` of its densest place.

    A vertical stem seen in plan piles its slab's points onto a small ring, denser
    than a leaf crossing the slab (spread along its width): the mean shift (flat
    kernel of ``radius``) starts at the point with most neighbours within half of
    ``radius`` and settles on the stem's ring.
    """
    tree = cKDTree(q)
    n_near = tree.query_ball_point(q, r=radius / 2.0, return_length=True)
    c = q[int(np.argmax(n_near))]
    inside = np.zeros(len(q), dtype=bool)
    for _ in range(rounds):
        now = np.linalg.norm(q - c, axis=1) <= radius
        if (now == inside).all():
            break
        inside = now
        c = q[inside].mean(axis=0)
    return np.linalg.norm(q - c, axis=1) <= radius


def _column_axis(cen: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Unit axis of the line through the section centres ``cen``, pointing up (``up`` for one centre)."""
    if len(cen) < 2:
        return up
    axis = np.linalg.svd(cen - cen.mean(0), full_matrices=False)[2][0]
    return axis if axis @ up >= 0 else -axis


def _straight_prefix(cen: np.ndarray, *, tol: float, start: int = 3, persist: int = 3) -> int:
    """How many of the section centres ``cen`` (bottom first) stay on one straight column.

    Above the first ``start``, the column ends at the first centre from which
    the next ``persist`` centres (or all that are left) all lie farther than
    ``tol`` from the line fitted through the centres below it: where a leaf
    leaves the stem at a slant and the stem's own sections are hidden (too
    wide to pass), the chain links on into the leaf's sections, which step
    sideways slab after slab. One stray centre (a section pulled aside by a
    leaf base, or half a stem seen from one side) does not end it.
    """
    for k in range(start, len(cen)):
        below = cen[:k]
        mu = below.mean(axis=0)
        d = np.linalg.svd(below - mu, full_matrices=False)[2][0]
        r = cen[k : k + persist] - mu
        off = np.linalg.norm(r - np.outer(r @ d, d), axis=1)
        if (off > tol).all():
            return k
    return len(cen)


def chain_sections(sections: list, *, link: float) -> list[list]:
    """Link sections of consecutive slabs lying above each other into chains.

    A section links to the nearest section (within ``link``) of the slab
    below or the one below that which still ends its chain. The candidates
    come from a KD-tree of those two slabs' centres (a field holds thousands
    of sections per slab: comparing every pair grew with the square of the
    plot's area) and are weighed in the same order with the same distances
    as a scan over all of them, so the chains are the same.
    """
    by_level: dict[int, list[int]] = {}
    for i, s in enumerate(sections):
        by_level.setdefault(s[0], []).append(i)
    centre = np.array([s[1] for s in sections], dtype=np.float64).reshape(-1, 2)
    chain_of = [-1] * len(sections)
    chains: list[list] = []
    reach = link * (1.0 + 1e-9) + 1e-300  # a hair wider than ``link``: the exact test is below
    for lv in sorted(by_level):
        below = np.array(by_level.get(lv - 1, []) + by_level.get(lv - 2, []), dtype=np.int64)
        cand: list[list[int]] = [[] for _ in by_level[lv]]
        if len(below):
            hits = cKDTree(centre[below]).query_ball_point(centre[by_level[lv]], r=reach)
            cand = [sorted(hh) for hh in hits]  # positions in ``below``: its order, as the full scan
        for i, near in zip(by_level[lv], cand):
            best, bd = -1, link
            for j in below[near].tolist():
                d = float(np.linalg.norm(sections[i][1] - sections[j][1]))
                if d <= bd and chains[chain_of[j]][-1] is sections[j]:
                    best, bd = j, d
            if best >= 0:
                chain_of[i] = chain_of[best]
                chains[chain_of[i]].append(sections[i])
            else:
                chain_of[i] = len(chains)
                chains.append([sections[i]])
    return chains


class Slabs:
    """Rows of each slab (points with ``low`` of one ``level``), ascending, without rescanning every point.

    Any integer label serves as the level: the plants stages group a plot's rows by piece or by
    plant with it (``low`` all true).
    """

    def __init__(self, level: np.ndarray, low: np.ndarray, xy: np.ndarray | None = None) -> None:
        idx = np.flatnonzero(low)
        lv = level[idx]
        order = np.argsort(lv, kind="stable")
        self._rows, self._lv = idx[order], lv[order]
        self._xy = xy
        self._trees: dict[int, cKDTree] = {}

    def rows(self, lv: int) -> np.ndarray:
        a, b = np.searchsorted(self._lv, [lv, lv + 1])
        return self._rows[a:b]

    def rows_near(self, lv: int, centre: np.ndarray, radius: float) -> np.ndarray:
        """Rows of slab ``lv`` whose ``xy`` may lie within ``radius`` of ``centre`` (a superset, ascending).

        From a KD-tree of the slab's points (built on first use), with a hair of slack: the
        caller applies the exact test. Without ``xy``, every row of the slab.
        """
        rows = self.rows(lv)
        if self._xy is None or len(rows) < 64:
            return rows
        tree = self._trees.get(lv)
        if tree is None:
            tree = self._trees[lv] = cKDTree(self._xy[rows])
        hit = tree.query_ball_point(np.asarray(centre, dtype=np.float64), r=radius * (1.0 + 1e-9) + 1e-300)
        return rows[np.sort(np.asarray(hit, dtype=np.int64))]


def extend_down(chain: list, xy: np.ndarray, h: np.ndarray, slabs: Slabs, *, min_points: int = 5) -> list:
    """Follow a stem column down to the soil where leaf bases hide it from the section test.

    Low on the stem, leaves leave it every few centimetres: a slab's 2D
    cluster is then the stem ring plus leaf bases, too wide to be a section,
    and the column found starts above them. Below its lowest section, the
    points of each slab within 1.25 stem radii of the column's centre (the
    median of the points there, so leaf bases pull it little) continue it,
    down to the lowest slab, with at most one empty slab between.
    """
    ch = list(chain)
    r = float(np.median([c[2] for c in ch]))
    lv, miss = ch[0][0] - 1, 0
    while lv >= 0 and miss < 2:
        idx = slabs.rows_near(lv, ch[0][1], 1.25 * r)  # the slab's points, or those near the column
        near = idx[np.linalg.norm(xy[idx] - ch[0][1], axis=1) <= 1.25 * r]
        if len(near) < min_points:
            miss += 1
            lv -= 1
            continue
        ch.insert(0, (int(lv), np.median(xy[near], axis=0), r, float(h[near].mean())))
        miss = 0
        lv -= 1
    return ch


def stems_in_cluster(points: np.ndarray, stems: list[Stem], *, spacing: float) -> list[int]:
    """Indices of the stems whose foot lies on this cluster's points (within radius + 3 spacings).

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The cluster's points.
    stems : list of Stem
        The scene's stems (:func:`find_stems`), same unit.
    spacing : float
        Point spacing, unit of ``points``.

    Returns
    -------
    list of int
    """
    pts = as_points(points)
    if not stems or not len(pts):
        return []
    d, _ = cKDTree(pts).query(np.array([s.foot for s in stems]), workers=-1)
    return [i for i, s in enumerate(stems) if d[i] <= s.radius + 3.0 * spacing]


def _stem_sources(
    work: np.ndarray, graph: sparse.csr_matrix, feet: np.ndarray, *, min_part: int = 50, tree: cKDTree | None = None
) -> np.ndarray:
    """Graph source of every stem: the point nearest its foot on a part of the graph that holds a plant.

    The point nearest the foot can be a stray one off the graph (the stem's
    lowest ring is soil-labelled): the plant would then reach nothing and lose
    its leaves to a neighbour. Points of graph parts smaller than ``min_part``
    points are not sources (unless nothing else is left). ``tree``: ``cKDTree(work)``, used
    when every point may be a source (the same tree as one of ``work[ok]`` then).
    """
    n_comp, comp = graph_components(graph, symmetric=True)
    size = np.bincount(comp, minlength=n_comp)
    ok = np.flatnonzero(size[comp] >= min(min_part, int(size.max())))
    _, j = (tree if tree is not None and len(ok) == len(work) else cKDTree(work[ok])).query(feet)
    return ok[np.atleast_1d(j)]


def assign_plants(
    points: np.ndarray,
    leaf_labels: np.ndarray,
    stems: list[Stem],
    *,
    spacing: float,
    graph_radius: float = 2.5,
    k: int = 12,
    attach_fraction: float = 0.1,
    max_points: int | None = None,
) -> np.ndarray:
    """Plant index of every point.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        All plant points of the scene.
    leaf_labels : (N,) array_like of int
        Leaf id per point, -1 for none (stem, unassigned). Ids are global.
    stems : list of Stem
    spacing : float
        Point spacing (unit of ``points``).
    graph_radius : float
        Longest graph edge, in spacings (of the thinned points when thinned).
    k : int
        Graph neighbours per point.
    attach_fraction : float
        Fraction of a leaf's points, nearest to a base along the graph, that
        vote for its plant.
    max_points : int, optional
        Point budget of the graph: a larger cloud is thinned to one point per
        voxel (:func:`laiflow.geometry._core.thinning.thin_to_budget`) and every point
        takes the plant and geodesic distance of its nearest kept point. None:
        the graph holds every point.

    Returns
    -------
    (N,) ndarray of int32
        Index into ``stems``; every leaf is whole in one plant. Points no base
        reaches along the graph take the stem nearest horizontally to them
        (-1 only when there are no stems).

    Examples
    --------
    Two stems and a leaf (id 0) leaving the one at x = 0 towards the other:

    >>> a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24, endpoint=False), np.arange(0, 0.3, 0.004))
    >>> stem = np.c_[0.01 * np.cos(a.ravel()), 0.01 * np.sin(a.ravel()), z.ravel()]
    >>> x, y = np.meshgrid(np.arange(0.012, 0.2, 0.003), np.arange(-0.01, 0.011, 0.003))
    >>> leaf = np.c_[x.ravel(), y.ravel(), np.full(x.size, 0.2)]
    >>> pts = np.vstack([stem, stem + [0.3, 0, 0], leaf])
    >>> stems = find_stems(pts, up=np.array([0, 0, 1.0]), offset=0.0, spacing=0.003)
    >>> labels = np.r_[np.full(2 * len(stem), -1), np.zeros(len(leaf), int)]
    >>> owner = assign_plants(pts, labels, stems, spacing=0.003)[-len(leaf):]
    >>> [round(float(stems[i].base[0]), 3) + 0.0 for i in np.unique(owner)]
    [0.0]
    """
    pts = as_points(points)
    lab = np.asarray(leaf_labels).reshape(-1)
    if len(lab) != len(pts):
        raise UsageError(f"leaf_labels has {len(lab)} rows, points {len(pts)}; pass one label per point")
    if not (np.isfinite(spacing) and spacing > 0):
        raise UsageError(f"spacing must be positive, got {spacing}; measure it first (median NN distance)")
    n = len(pts)
    if not stems or n == 0:
        return np.full(n, -1, dtype=np.int32)
    th = thin_to_budget(pts, max_points=max_points, spacing=spacing)
    work = pts[th.keep]
    step = max(float(spacing), point_spacing(work)) if th.thinned and len(work) > 1 else float(spacing)
    tree = cKDTree(work)  # the graph's and the sources' (one build of the scene's plant points)
    graph = neighbourhood_graph(work, radius=graph_radius * step, k=k, tree=tree)
    feet = np.array([s.foot for s in stems])
    geo, plant = geodesic_from(graph, _stem_sources(work, graph, feet, tree=tree), symmetric=True)
    geo, plant = geo[th.nearest], plant[th.nearest]
    lost = plant < 0
    if lost.any():
        axes = np.array([s.axis for s in stems])
        rel = pts[lost][:, None, :] - feet[None, :, :]
        along = np.einsum("nsk,sk->ns", rel, axes)
        perp = np.linalg.norm(rel - along[..., None] * axes[None], axis=2)
        plant[lost] = np.argmin(perp, axis=1)
        geo[lost] = np.inf
    out = plant.astype(np.int32)
    leaves = np.unique(lab[lab >= 0])
    if len(leaves):
        order = np.lexsort((geo, lab))
        sl = lab[order]
        starts = np.searchsorted(sl, leaves)
        ends = np.searchsorted(sl, leaves, side="right")
        for a, b in zip(starts, ends):
            take = order[a : a + max(1, int(np.ceil(attach_fraction * (b - a))))]
            votes = np.bincount(plant[take], minlength=len(stems))
            out[order[a:b]] = int(np.argmax(votes))
    return out


#: Midrib points back from a leaf's base end over which its base heading is taken: 3 (skeleton
#: nodes). On ``tune`` exp6 (seed 0, 43 matched leaves) 2, 3 and 5 put the same 2 leaves on
#: a wrong plant; 3 kept (the middle).
BASE_HEADING_NODES = 3
#: Weight of a stem's distance along a leaf's base heading (behind its base end or ahead of it)
#: against its distance off that heading (:func:`stem_behind_base`): 0.25, unitless (both in
#: metres). On ``tune`` exp3-6 (seed 0, 144 leaves matched at IoU >= 0.5) 0, 0.25, 0.5 and 1 put
#: 11, 9, 9 and 10 on a plant other than their own (the graph vote of :func:`assign_plants` alone:
#: 12; weighing only the distance behind: 11, 9, 11, 11).
ALONG_WEIGHT = 0.25


def stem_behind_base(
    midrib: np.ndarray,
    stems: list[Stem],
    *,
    up: np.ndarray,
    heading_nodes: int = BASE_HEADING_NODES,
    along_weight: float = ALONG_WEIGHT,
) -> int:
    """Index of the stem a leaf grows from: the one its midrib heads back to from its base end.

    A leaf leaves its stem outwards, so its midrib, followed back past its base end, runs to
    its stem, even where its base was cut off (a crossing leaf, the stem's level sets) and the
    base end lies nearer a neighbour's stem. In plan (across ``up``), each stem foot scores its
    distance from the ray back from the base end along the heading of the last
    ``heading_nodes`` midrib points (from the base end itself for a foot ahead of it, under the
    leaf), plus ``along_weight`` times its distance along that heading, behind or ahead: of two
    stems on the line, the nearer; a stem the leaf passes over is not its own.

    Parameters
    ----------
    midrib : (K, 3) ndarray of float
        The leaf's midrib, base end first (``Leaf.midrib_m``), unit of the stems.
    stems : list of Stem
        Candidate stems (not empty).
    up : (3,) array_like of float
        Unit soil normal.
    heading_nodes, along_weight
        See the module constants :data:`BASE_HEADING_NODES` and :data:`ALONG_WEIGHT`.

    Returns
    -------
    int
        Index into ``stems``. A midrib of one point (no heading): the stem nearest in plan.

    Examples
    --------
    A leaf whose base end lies between two stems, heading back towards the one at x = 0:

    >>> st = [Stem(np.array([x, 0.0, 0.0]), np.array([x, 0.0, 0.0]), np.array([0, 0, 1.0]), 0.3, 0.01)
    ...       for x in (0.0, 0.2)]
    >>> mid = np.c_[np.linspace(0.12, 0.4, 8), np.zeros(8), np.full(8, 0.3)]
    >>> stem_behind_base(mid, st, up=np.array([0, 0, 1.0]))
    0
    """
    if not stems:
        raise UsageError("stem_behind_base needs at least one stem")
    u = check_up(up)
    mid = np.asarray(midrib, dtype=np.float64).reshape(-1, 3)
    feet = np.array([s.foot for s in stems], dtype=np.float64)
    plan = lambda v: v - np.outer(v @ u, u)  # noqa: E731
    rel = plan(feet - mid[0])
    heading = plan((mid[0] - mid[min(int(heading_nodes), len(mid) - 1)])[None])[0]
    n = float(np.linalg.norm(heading))
    if n == 0.0:
        return int(np.argmin(np.linalg.norm(rel, axis=1)))
    heading /= n
    behind = rel @ heading
    off = np.where(behind > 0, np.linalg.norm(rel - np.outer(behind, heading), axis=1), np.linalg.norm(rel, axis=1))
    return int(np.argmin(off + along_weight * np.abs(behind)))
