"""The base of a cloud without soil: the stem foot (the lowest compact stem section), not the lowest point.

A plant cut out of its soil or pot (or a scan cropped above the soil) has no soil plane;
heights, Eq. 8's reconstructed plant height and inclinations are then measured from a
base plane normal to up. Through the lowest points, a few strays below the stem foot
(soil crumbs, a root, depth noise) lower it and make the plant too tall (Eq. 8 squares
the error into the areas). The stem foot is where the lowest stem column
(:func:`laiflow.geometry.plants.stems.find_stems`: round sections narrower than a stem,
stacked above each other) begins; strays below it do not form such a column.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from laiflow.geometry._core.checks import as_points, check_up

__all__ = ["BASE_PERCENTILE", "Base", "fallback_base"]

logger = logging.getLogger(__name__)

#: Where no stem column is found (no stem in the cloud), the base passes through this
#: percentile of the heights along up: the lowest points, less the few strays below them.
BASE_PERCENTILE = 0.1
#: Widest stem section searched, in point spacings: 20 (a 6 cm stem at the 3 mm spacing of
#: the ring-camera reconstructions; chosen on the tune scenes exp1-exp6, seeds 0-4, soil cut
#: away by their labels, at density 1 and 0.1: a foot was found on every one, within 1.1 cm of the truth).
FOOT_DIAMETER_SPACINGS = 20.0
#: Shortest stem column, in point spacings: 12 (4 cm at 3 mm; same tune scenes).
FOOT_COLUMN_SPACINGS = 12.0
#: The foot is this percentile of the heights of the points near the stem's axis in a window
#: of FOOT_WINDOW_SLABS slabs above the lowest point reached down the axis: 5, in 2 slabs. On
#: the tune scenes exp1-exp6, seeds 0-2, soil cut away by their labels, at density 1 (2-4 mm
#: spacing) and 0.1 (4-6 mm), the error against the truth's foot was -1.8 +- 2.8 mm and
#: +2.5 +- 4.3 mm (mean, rms); the 10th percentile gave -0.4 and +4.4 mm, one slab -3.8 and +1.0 mm.
FOOT_PERCENTILE = 5.0
FOOT_WINDOW_SLABS = 2.0
#: Stems are searched in this lower share of the cloud's height range (relative to the plant):
#: a stem foot hidden under its lowest leaves shows within the lower half of the plant.
FOOT_SEARCH_SHARE = 0.5


@dataclass(frozen=True)
class Base:
    """The base plane ``up . x + offset = 0`` of a cloud without soil.

    Attributes
    ----------
    offset : float
        The plane's offset, in the units of the points.
    foot : (3,) ndarray of float or None
        Centre of the lowest stem section (None: no stem column was found).
    how : str
        One line: ``"stem foot at (x, y, z)"`` or why the lowest points were taken.
    """

    offset: float
    foot: np.ndarray | None
    how: str


def fallback_base(points: np.ndarray, *, up: np.ndarray, spacing: float) -> Base:
    """Base of a cloud without soil: through the stem foot, or the lowest points when no stem is found.

    Parameters
    ----------
    points : (N, 3) ndarray of float
        The cloud (plants, with or without strays), any length unit.
    up : (3,) array_like of float
        Unit up direction.
    spacing : float
        Measured point spacing, unit of `points`; every threshold is relative to it.

    Returns
    -------
    Base
        Through the bottom of the lowest stem column: from its lowest section down its
        axis (points within a stem radius and two spacings of it) while the points follow
        each other within a slab, then the :data:`FOOT_PERCENTILE`-th percentile of the
        heights of the axis points within :data:`FOOT_WINDOW_SLABS` slabs above the lowest
        reached. Without a stem, through the :data:`BASE_PERCENTILE`-th percentile of the heights.

    Examples
    --------
    A 1 cm stem 40 cm tall on z = 0 (3 mm spacing) with three strays 10 cm below its foot:

    >>> a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 20, endpoint=False), np.arange(0, 0.4, 0.003))
    >>> stem = np.c_[0.01 * np.cos(a.ravel()), 0.01 * np.sin(a.ravel()), z.ravel()]
    >>> strays = np.array([[0.02, 0.0, -0.1], [0.0, 0.03, -0.12], [-0.01, 0.0, -0.09]])
    >>> b = fallback_base(np.vstack([stem, strays]), up=np.array([0, 0, 1.0]), spacing=0.003)
    >>> round(-b.offset, 3) + 0.0, b.how.startswith("stem foot")
    (0.0, True)
    """
    from laiflow.geometry.plants.stems import find_stems

    pts = as_points(points)
    u = check_up(up)
    if not len(pts):
        return Base(0.0, None, "no points")
    h = pts @ u
    lowest = -float(np.percentile(h, BASE_PERCENTILE))
    if not (np.isfinite(spacing) and spacing > 0) or len(pts) < 20:
        return Base(lowest, None, f"lowest points ({BASE_PERCENTILE:g}th percentile of the heights): too few points")
    h0 = float(h.min())
    span = float(np.percentile(h, 100 - BASE_PERCENTILE)) - h0
    stems = find_stems(
        pts,
        up=u,
        offset=-h0,
        spacing=spacing,
        max_diameter=FOOT_DIAMETER_SPACINGS * spacing,
        min_length=FOOT_COLUMN_SPACINGS * spacing,
        search_height=max(FOOT_SEARCH_SHARE * span, 2 * FOOT_COLUMN_SPACINGS * spacing),
        max_foot_rise=FOOT_COLUMN_SPACINGS * spacing,
    )
    if not stems:
        return Base(lowest, None, f"lowest points ({BASE_PERCENTILE:g}th percentile of the heights): no stem column")
    stem = min(stems, key=lambda s: float(s.foot @ u))
    foot = np.asarray(stem.foot, float)
    dz = max(3.0 * spacing, FOOT_DIAMETER_SPACINGS * spacing / 6.0)  # find_stems' slab
    rel = pts - foot
    along = rel @ stem.axis
    off = np.linalg.norm(rel - np.outer(along, stem.axis), axis=1)
    hf = float(foot @ u)
    axial = off <= stem.radius + 2.0 * spacing
    # Down the axis from the lowest section while the points follow each other within a slab: a
    # sparse stem's lowest slabs hold too few points for a section; strays below leave a gap.
    below = np.sort(h[axial & (h < hf)])[::-1]
    end = hf - 0.5 * dz
    for z in below:
        if end - z > dz:
            break
        end = min(end, float(z))
    near = axial & (h >= end) & (h <= end + FOOT_WINDOW_SLABS * dz)
    level = float(np.percentile(h[near], FOOT_PERCENTILE)) if near.sum() >= 5 else end
    where = ", ".join(f"{c:.4g}" for c in foot)
    logger.debug("fallback_base: %d stem columns; lowest foot at %s, level %.6g", len(stems), where, level)
    return Base(-level, foot, f"stem foot at ({where})")
