"""The soil plane of points a label column says are soil (for clouds segmented beforehand)."""

from __future__ import annotations

import numpy as np

from laiflow.geometry._core.checks import as_points, unit_vector

__all__ = ["labelled_soil_plane"]

#: Smallest ratio of the second to the first singular value of the centred soil points
#: for them to span a plane (below it they lie on a line): a numerical tolerance.
_FLAT_RATIO = 1e-6


def labelled_soil_plane(points: np.ndarray, *, towards: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through soil points, its normal turned towards ``towards``.

    Parameters
    ----------
    points : (M, 3) ndarray of float, any length unit
        The points labelled soil, M >= 3.
    towards : (3,) array_like of float
        A direction the normal must make an acute angle with (the up axis, or
        from the soil towards the plants).

    Returns
    -------
    normal : (3,) ndarray of float
        Unit normal of the plane: the least principal axis of the points.
    offset : float
        ``normal @ x + offset = 0`` on the plane, which passes through the median
        height of the points along ``normal`` (a few mislabelled points do not
        move it). Units of ``points``.

    Raises
    ------
    ValueError
        Fewer than 3 points, or points on one line: no plane.
    """
    pts = as_points(points)
    direction = unit_vector(np.asarray(towards, dtype=float), name="towards")
    if len(pts) < 3:
        raise ValueError(f"{len(pts)} soil point(s) span no plane; at least 3 are needed")
    centred = pts - pts.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if not s[0] > 0 or s[1] < _FLAT_RATIO * s[0]:
        raise ValueError(f"the {len(pts)} soil points lie on a line (or one point) and span no plane")
    normal = vt[2] if float(vt[2] @ direction) >= 0 else -vt[2]
    return normal.copy(), -float(np.median(pts @ normal))
