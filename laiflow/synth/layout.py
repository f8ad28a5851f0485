"""Plant positions of the synthetic plots (metres, rows along +x).

Rows are ``ROW_SPACING_M`` = 22 inches = 0.5588 m apart (US standard, as in
Zermas et al. 2017, Fig. 8); plants in a row ``IN_ROW_SPACING_M`` = 0.2 m apart
with a jitter of +- 3 cm along and +- 1.5 cm across the row. Our reading of Fig. 8:

=========  ======  ==========================================================
layout     plants  arrangement
=========  ======  ==========================================================
``exp1``   1       a single plant
``exp2``   2       one plant in each of two rows, shifted along the row so
                   their leaves do not overlap in top view
``exp3``   3       three plants in one row (overlapping)
``exp4``   4       two rows x two plants
``exp5``   5       two rows x three plants with the middle plant of the
                   second row missing (a seeding gap)
``exp6``   6       two rows x three plants
``grid``   r x p   ``rows`` rows x ``plants_per_row`` plants (or the first
                   ``n_plants`` of them, row by row)
``row``    n       ``n_plants`` plants in one row
=========  ======  ==========================================================

Rows that curve (``row_bend_m``): the rows are concentric circular arcs. The first row
(row 0) is bent so that its two end plants stand ``row_bend_m`` off the straight line
(the chord) through them, measured at its middle plant (the arc's sagitta; positive:
towards +y, the side of the other rows). Every row keeps the in-row spacing along its own
arc and the row spacing between arcs, so the plot's ground area per plant is unchanged.
"""

from __future__ import annotations

import numpy as np

from laiflow.errors import UsageError

__all__ = ["IN_ROW_SPACING_M", "LAYOUTS", "ROW_SPACING_M", "layout_positions", "layout_slots"]

ROW_SPACING_M = 22 * 0.0254
IN_ROW_SPACING_M = 0.2
LAYOUTS = ("exp1", "exp2", "exp3", "exp4", "exp5", "exp6", "grid", "row")

_EXP_SLOTS = {  # (row, position in row)
    "exp1": [(0, 0)],
    "exp2": [(0, 0), (1, 0)],
    "exp3": [(0, 0), (0, 1), (0, 2)],
    "exp4": [(0, 0), (0, 1), (1, 0), (1, 1)],
    "exp5": [(0, 0), (0, 1), (0, 2), (1, 0), (1, 2)],
    "exp6": [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)],
}


def layout_slots(
    layout: str, *, n_plants: int | None = None, rows: int | None = None, plants_per_row: int | None = None
) -> list[tuple[int, int]]:
    """(row, position) of each plant of a layout.

    Raises
    ------
    UsageError
        Unknown layout or inconsistent counts.
    """
    if layout in _EXP_SLOTS:
        return list(_EXP_SLOTS[layout])
    if layout == "row":
        if n_plants is None or n_plants < 1:
            raise UsageError("layout 'row' needs n_plants >= 1; pass n_plants=...")
        return [(0, j) for j in range(int(n_plants))]
    if layout == "grid":
        r = int(rows if rows is not None else 2)
        if plants_per_row is None:
            if n_plants is None:
                raise UsageError("layout 'grid' needs plants_per_row or n_plants; pass one of them")
            plants_per_row = -(-int(n_plants) // r)
        p = int(plants_per_row)
        if r < 1 or p < 1:
            raise UsageError(f"layout 'grid' needs rows >= 1 and plants_per_row >= 1, got {r} and {p}")
        slots = [(i, j) for i in range(r) for j in range(p)]
        if n_plants is not None:
            if not 1 <= n_plants <= len(slots):
                raise UsageError(f"n_plants={n_plants} does not fit a {r} x {p} grid; use 1..{len(slots)}")
            slots = slots[: int(n_plants)]
        return slots
    raise UsageError(f"unknown layout {layout!r}; use one of {', '.join(LAYOUTS)}")


def layout_positions(
    slots: list[tuple[int, int]],
    *,
    rng: np.random.Generator | int | None = None,
    spacing_m: float = IN_ROW_SPACING_M,
    row_spacing_m: float = ROW_SPACING_M,
    along_jitter_m: float = 0.03,
    across_jitter_m: float = 0.015,
    row_shift_m: float = 0.0,
    row_bend_m: float = 0.0,
) -> np.ndarray:
    """Horizontal plant positions, centred on the origin.

    Parameters
    ----------
    slots : list of (int, int)
        (row, position in row) from :func:`layout_slots`.
    rng : Generator or int, optional
    spacing_m, row_spacing_m : float, optional
        In-row and between-row spacing.
    along_jitter_m, across_jitter_m : float, optional
        Uniform jitter half-widths.
    row_shift_m : float, optional
        Extra shift along +x of every odd row (used by ``exp2`` to separate plants).
    row_bend_m : float, optional
        Sagitta of row 0 over its length (first to last plant), metres: the rows are
        concentric arcs (see the module text); 0 keeps them straight.

    Returns
    -------
    xy : (P, 2) ndarray of float, metres
    """
    rng = np.random.default_rng(rng)
    s = np.asarray(slots, dtype=float).reshape(-1, 2)
    x = s[:, 1] * spacing_m + (s[:, 0] % 2) * row_shift_m
    y = s[:, 0] * row_spacing_m
    if row_bend_m:
        x, y = _bend(x, s[:, 0], row_spacing_m, float(row_bend_m))
    x = x + rng.uniform(-along_jitter_m, along_jitter_m, len(s))
    y = y + rng.uniform(-across_jitter_m, across_jitter_m, len(s))
    xy = np.stack([x, y], axis=1)
    return xy - 0.5 * (xy.min(axis=0) + xy.max(axis=0))


def _bend(x: np.ndarray, row: np.ndarray, row_spacing_m: float, bend_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Straight rows (along-row ``x``, row index ``row``) laid on concentric arcs, arc lengths kept.

    Row 0 is the arc through its first and last plant with sagitta ``bend_m``; the arcs' centre lies
    on the side of positive ``bend_m``, row ``i`` is ``i`` row spacings farther from row 0 along the radius.
    """
    x0 = x[row == 0] if (row == 0).any() else x
    length = float(x0.max() - x0.min())  # row 0's length along its arc, first to last plant
    if length <= 0:
        raise UsageError("row_bend_m needs rows of at least two plants; use row_bend_m=0 for single plants")
    if abs(bend_m) >= 0.3 * length:
        raise UsageError(
            f"row_bend_m={bend_m} m is too much for a {length:.2f} m row; use |row_bend_m| < {0.3 * length:.2f} "
            "(0.3 x the row length, about a half circle)"
        )
    from scipy.optimize import brentq

    # half the arc's angle: an arc of length L and half-angle phi has sagitta L (1 - cos phi) / (2 phi)
    phi = brentq(lambda a: length * (1.0 - np.cos(a)) / (2.0 * a) - abs(bend_m), 1e-12, np.pi)
    radius = np.copysign(0.5 * length / phi, bend_m)  # signed: the centre is at (middle, radius)
    mid = 0.5 * (x0.max() + x0.min())
    r_i = radius - row * row_spacing_m  # each row's signed radius; row i lies i spacings from row 0
    if (np.sign(r_i) != np.sign(radius)).any() or (np.abs(x - mid) > np.pi * np.abs(r_i)).any():
        raise UsageError(f"row_bend_m={bend_m} m curves the inner rows around the arcs' centre; bend less")
    theta = (x - mid) / r_i  # arc length from the middle over the row's own radius
    return mid + r_i * np.sin(theta), radius - r_i * np.cos(theta)
