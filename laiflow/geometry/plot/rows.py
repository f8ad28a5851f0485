"""Crop rows from the stems of a plot: direction, spacing, plants per row and gaps.

Maize is sown in straight rows: the stems of a row lie on a line, one plant spacing apart,
and the rows lie side by side one row spacing apart (wider than the plant spacing in every
common planting; 0.5-1.0 m rows, 0.1-0.3 m in the row). The row direction is the mean axis
of each stem's vector to its nearest neighbour (a row neighbour when the plants stand closer
in the row than across it); the stems split into rows where their offsets across that
direction jump by more than half the spacing a stem keeps from its neighbours.

Rows that curve (a field's rows follow its edge): when a row cut this way spans across its line
more than the split distance itself, its stems drifted across gradually - the rows bend, or they
ran together. The rows are then cut again across a curve shared by every row, a parabola
``c = k0 a + k1 a^2 / 2`` across the row direction (a circular arc's first terms; concentric
rows bend alike): its slope from the stems' nearest-neighbour steps (a step's slope is the
parabola's at the step's middle), refined once with the rows so found (one offset per row,
one parabola). Positions along such a row are distances from stem to stem, the spacing between
rows the distance from a row's stems to the next row's line.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

__all__ = ["PlotRows", "Row", "find_rows", "hull_area", "plant_places"]

#: A stem stands off its row's line by less than this share of the spacing to its neighbour
#: (seeders drop seeds within a few cm of the furrow; plants are 0.1-0.3 m apart in the row,
#: rows 0.5-1.0 m apart): 0.5 splits half-way between "same row" and "next row". Planting
#: geometry, not fitted.
ROW_SPLIT_SHARE = 0.5
#: An in-row gap longer than this many plant spacings holds missing plants (round(gap / spacing) - 1
#: of them): 1.5 is half-way between one spacing (no plant missing) and two (one missing). Not fitted.
GAP_SPACINGS = 1.5


@dataclass
class Row:
    """One crop row: its stems (indices into the plot's stems), in order along the row."""

    stems: list[int]
    #: Offset of the row's line across the row direction, metres.
    offset_m: float
    #: Positions of its stems along the row direction, metres, ascending.
    along_m: list[float]
    #: Plants missing in the row's gaps (in-row gaps longer than GAP_SPACINGS plant spacings).
    n_missing: int = 0

    @property
    def span_m(self) -> float:
        """Distance along the row from its first to its last stem, metres."""
        return float(self.along_m[-1] - self.along_m[0]) if self.along_m else 0.0


@dataclass
class PlotRows:
    """The rows of a plot (:func:`find_rows`)."""

    rows: list[Row]
    #: Unit row direction in the soil plane's 2D frame (None: a single stem has none).
    direction: np.ndarray | None
    #: Median distance between neighbouring stems of a row, metres (None: no row holds two).
    plant_spacing_m: float | None
    #: Median distance between neighbouring rows' lines, metres (None: one row).
    row_spacing_m: float | None
    notes: list[str] = field(default_factory=list)

    def to_dict(self, axes: np.ndarray | None = None, ids: list[int] | None = None) -> dict[str, object]:
        """JSON-able: direction (3D, input axes, when ``axes`` maps the 2D frame to 3D), spacings, rows.

        ``ids`` are the plant ids of the stems (default their indices), listed per row in order along it.
        """
        name = (lambda i: int(i)) if ids is None else (lambda i: int(ids[i]))
        d = None
        if self.direction is not None:
            d = self.direction if axes is None else axes.T @ self.direction
        return {
            "n_rows": len(self.rows),
            "direction": None if d is None else [round(float(x), 6) for x in d],
            "row_spacing_m": None if self.row_spacing_m is None else round(self.row_spacing_m, 6),
            "plant_spacing_m": None if self.plant_spacing_m is None else round(self.plant_spacing_m, 6),
            "rows": [
                {
                    "plants": [name(i) for i in r.stems],
                    "n_plants": len(r.stems),
                    "span_m": round(r.span_m, 6),
                    "n_missing": int(r.n_missing),
                }
                for r in self.rows
            ],
        }


def hull_area(xy: np.ndarray) -> float | None:
    """Area of the 2D convex hull of ``xy`` (None for fewer than 3 points or a degenerate set)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) < 3:
        return None
    try:
        return float(ConvexHull(xy).volume)  # a 2D hull's "volume" is its area
    except QhullError:
        return None


def _direction(xy: np.ndarray) -> np.ndarray:
    """Mean axis of the stems' nearest-neighbour vectors (axial: v and -v count alike)."""
    tree = cKDTree(xy)
    _, nn = tree.query(xy, k=2)
    v = xy[nn[:, 1]] - xy
    ang = np.arctan2(v[:, 1], v[:, 0])
    theta = 0.5 * np.arctan2(np.sin(2 * ang).sum(), np.cos(2 * ang).sum())
    return np.array([np.cos(theta), np.sin(theta)])


def find_rows(xy: np.ndarray, *, row_spacing_m: float | None = None, plant_spacing_m: float | None = None) -> PlotRows:
    """The crop rows of stems at ``xy`` (metres, in the soil plane).

    Parameters
    ----------
    xy : (N, 2) ndarray of float
        Stem bases in the soil plane, metres.
    row_spacing_m, plant_spacing_m : float, optional
        The planting geometry when known (``--row-spacing``, ``--plant-spacing``): stems are in
        different rows when their offsets differ by more than half the row spacing, and gaps are
        counted in plant spacings. Without them both are measured from the stems.

    Returns
    -------
    PlotRows
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) == 0:
        return PlotRows([], None, None, None)
    if len(xy) == 1:
        return PlotRows([Row([0], 0.0, [0.0])], None, None, None)
    d = _direction(xy)
    found = _rows_along(xy, d, row_spacing_m, plant_spacing_m)
    if row_spacing_m is None or plant_spacing_m is None:
        return found
    # With the planting geometry given, the rows may also run across the nearest-neighbour axis
    # (two plants, one in each of two rows, stand nearest across the rows): when rows along that
    # axis would have at least as many empty places as plants (no planted row is mostly gaps),
    # the other arrangement is taken if its plant places match the stems found better.
    n = len(xy)
    if plant_places(found, plant_spacing_m) < 2 * n:
        return found
    other = _rows_along(xy, np.array([-d[1], d[0]]), row_spacing_m, plant_spacing_m)
    if abs(plant_places(other, plant_spacing_m) - n) < abs(plant_places(found, plant_spacing_m) - n):
        return other
    return found


def plant_places(rows: PlotRows, plant_spacing_m: float) -> int:
    """Plant places of the rows: each row's span in whole plant spacings, plus one (its gaps included)."""
    return int(sum(round(r.span_m / plant_spacing_m) + 1 for r in rows.rows))


def _cut(a: np.ndarray, c: np.ndarray, split: float) -> list[Row]:
    """Stems at along-row ``a`` and across-row ``c`` cut into rows where ``c`` jumps by more than ``split``."""
    order = np.argsort(c, kind="stable")
    cuts = np.flatnonzero(np.diff(c[order]) > split) + 1
    rows = []
    for members in np.split(order, cuts):
        along = members[np.argsort(a[members], kind="stable")]
        rows.append(Row([int(i) for i in along], float(np.mean(c[members])), [float(x) for x in a[along]]))
    return rows


def _spread(rows: list[Row], c: np.ndarray) -> float:
    """The largest extent across the row direction of one row's stems."""
    return max(float(np.ptp(c[r.stems])) for r in rows)


def _arc(k0: float, k1: float, a: np.ndarray) -> np.ndarray:
    """Arc length from ``a = 0`` along the parabola ``c = k0 a + k1 a^2 / 2``."""

    def prim(u: np.ndarray) -> np.ndarray:  # the integral of sqrt(1 + u^2)
        return 0.5 * (u * np.sqrt(1.0 + u * u) + np.arcsinh(u))

    if k1 == 0.0:
        return a * np.sqrt(1.0 + k0 * k0)
    return (prim(k0 + k1 * a) - prim(np.asarray(k0))) / k1


def _polyline_distance(pts: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline through ``line``'s points in order (a point: to it)."""
    if len(line) == 1:
        return np.linalg.norm(pts - line[0], axis=1)
    p0, seg = line[:-1], np.diff(line, axis=0)
    t = np.einsum("nsk,sk->ns", pts[:, None, :] - p0[None], seg) / np.einsum("sk,sk->s", seg, seg)
    foot = p0[None] + np.clip(t, 0.0, 1.0)[..., None] * seg[None]
    return np.linalg.norm(pts[:, None, :] - foot, axis=2).min(axis=1)


def _bent_rows(xy: np.ndarray, a: np.ndarray, c: np.ndarray, split: float) -> tuple[list[Row], float | None]:
    """Rows cut across a parabola shared by all rows (module text), and their spacing.

    A row's stems are ordered along the parabola and its along-row positions are distances stem to
    stem (each row's own arc: inner rows bend more than the shared parabola); the row spacing is the
    median distance of a row's stems to the next row's line (the polyline through its stems).
    """
    a = a - float(np.median(a))  # the parabola's vertex term about the plot's middle
    _, nn = cKDTree(xy).query(xy, k=2)
    da, dc, mid = a[nn[:, 1]] - a, c[nn[:, 1]] - c, 0.5 * (a[nn[:, 1]] + a)
    # a step's slope dc / da is the parabola's slope k0 + k1 a at the step's middle: dc = (k0 + k1 mid) da
    k0, k1 = np.linalg.lstsq(np.c_[da, da * mid], dc, rcond=None)[0]
    rows = _cut(a, c - (k0 * a + 0.5 * k1 * a * a), split)
    # refine once with the rows found: one offset per row, one parabola for all
    row_of = np.empty(len(a), np.int64)
    for k, r in enumerate(rows):
        row_of[r.stems] = k
    design = np.c_[np.eye(len(rows))[row_of], a, 0.5 * a * a]
    coef = np.linalg.lstsq(design, c, rcond=None)[0]
    k0, k1 = float(coef[-2]), float(coef[-1])
    rows = _cut(a, c - (k0 * a + 0.5 * k1 * a * a), split)
    s = _arc(k0, k1, a)  # orders each row's stems along its arc
    for r in rows:
        r.stems = [r.stems[i] for i in np.argsort(s[r.stems], kind="stable")]
        step = np.linalg.norm(np.diff(xy[r.stems], axis=0), axis=1)  # along the row's own arc, stem to stem
        r.along_m = [float(x) for x in s[r.stems[0]] + np.r_[0.0, np.cumsum(step)]]
    ordered = sorted(rows, key=lambda r: r.offset_m)
    gaps = [float(np.median(_polyline_distance(xy[p.stems], xy[q.stems]))) for p, q in itertools.pairwise(ordered)]
    return rows, (float(np.median(gaps)) if gaps else None)


def _rows_along(xy: np.ndarray, d: np.ndarray, row_spacing_m: float | None, plant_spacing_m: float | None) -> PlotRows:
    """The stems at ``xy`` cut into rows along the unit direction ``d`` (across a shared curve when they bend)."""
    across = np.array([-d[1], d[0]])
    a, c = xy @ d, xy @ across
    nn_dist = float(np.median(cKDTree(xy).query(xy, k=2)[0][:, 1]))
    split = ROW_SPLIT_SHARE * (row_spacing_m if row_spacing_m is not None else nn_dist)
    rows, bent_row_spacing = _cut(a, c, split), None
    if len(xy) >= 3 and _spread(rows, c) > split:  # a row wider across than the split itself: rows bend
        rows, bent_row_spacing = _bent_rows(xy, a, c, split)
    gaps = np.concatenate([np.diff(r.along_m) for r in rows if len(r.stems) > 1] or [np.zeros(0)])
    measured_plant = float(np.median(gaps)) if len(gaps) else None
    offsets = np.sort([r.offset_m for r in rows])
    measured_row = float(np.median(np.diff(offsets))) if len(rows) > 1 else None
    if bent_row_spacing is not None:
        measured_row = bent_row_spacing
    step = plant_spacing_m if plant_spacing_m is not None else measured_plant
    if step:
        for r in rows:
            g = np.diff(r.along_m)
            r.n_missing = int(sum(round(x / step) - 1 for x in g if x > GAP_SPACINGS * step))
    return PlotRows(rows, d, measured_plant, measured_row)
