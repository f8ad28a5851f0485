"""The point cloud that flows through laiflow.

Label, don't delete: stages never drop rows. They write per-point labels
(``cls``, ``leaf_id``, ``plant_id``) so every output lines up with the input
row for row.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

__all__ = ["Cloud", "PointClass", "coordinate_step"]


class PointClass(IntEnum):
    """Per-point class codes, as written to ``segmented.ply`` (uchar ``class``)."""

    GROUND = 0
    STEM = 1
    LEAF = 2
    NOISE = 3
    UNASSIGNED = 4


#: Coordinates whose magnitude exceeds this (input units) are recentred on load.
RECENTRE_ABOVE = 1.0e3


@dataclass
class Cloud:
    """A point cloud with per-point labels.

    Parameters
    ----------
    points : (N, 3) ndarray of float64
        Coordinates in input units, recentred: input coordinates are
        ``points + offset``.
    offset : (3,) ndarray of float64
        What was subtracted on load (non-zero for UTM-sized coordinates).
    colors : (N, 3) ndarray of float32 in [0, 1], optional
    normals : (N, 3) ndarray of float32, optional
    fields : dict of str to (N,) ndarray
        Any other per-point scalar field of the file (intensity, confidence, ...).
    source : str, optional
        Path of the file it was read from.
    row_index : (N,) ndarray of int64
        Row of each point in the input file (differs from ``arange(N)`` only
        when rows with NaN/Inf coordinates were dropped on read).
    meta : dict
        Reader facts: ``format``, ``n_input_rows``, ``n_dropped_nonfinite``, ``notes``.
    """

    points: np.ndarray
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    source: str | None = None
    row_index: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    cls: np.ndarray = field(init=False)
    leaf_id: np.ndarray = field(init=False)
    plant_id: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got shape {pts.shape}")
        self.points = np.ascontiguousarray(pts)
        self.offset = np.asarray(self.offset, dtype=np.float64).reshape(3)
        n = len(self.points)
        if self.colors is not None:
            self.colors = np.asarray(self.colors, dtype=np.float32).reshape(n, 3)
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float32).reshape(n, 3)
        self.fields = {k: np.asarray(v).reshape(n) for k, v in self.fields.items()}
        if self.row_index is None:
            self.row_index = np.arange(n, dtype=np.int64)
        self.cls = np.full(n, PointClass.UNASSIGNED, dtype=np.uint8)
        self.leaf_id = np.full(n, -1, dtype=np.int32)
        self.plant_id = np.full(n, -1, dtype=np.int32)

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def from_input(
        cls,
        points: np.ndarray,
        *,
        colors: np.ndarray | None = None,
        normals: np.ndarray | None = None,
        fields: dict[str, np.ndarray] | None = None,
        source: str | None = None,
        meta: dict[str, Any] | None = None,
    ) -> Cloud:
        """Build a cloud from raw input coordinates.

        Drops rows with NaN or Inf coordinates (counted in
        ``meta["n_dropped_nonfinite"]``) and recentres coordinates larger than
        :data:`RECENTRE_ABOVE` so float precision is never an issue.
        """
        raw = np.asarray(points, dtype=np.float64)
        if raw.ndim != 2 or raw.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got shape {raw.shape}")
        meta = dict(meta or {})
        finite = np.isfinite(raw).all(axis=1)
        n_bad = int((~finite).sum())
        meta.setdefault("n_input_rows", len(raw))
        meta["n_dropped_nonfinite"] = n_bad
        keep = np.flatnonzero(finite)
        pts = raw[keep]
        offset = np.zeros(3)
        if len(pts) and np.abs(pts).max() > RECENTRE_ABOVE:
            offset = np.floor(np.median(pts, axis=0))
            pts = pts - offset

        def _take(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[keep]

        return cls(
            points=pts,
            offset=offset,
            colors=_take(colors),
            normals=_take(normals),
            fields={k: np.asarray(v)[keep] for k, v in (fields or {}).items()},
            source=source,
            row_index=keep.astype(np.int64),
            meta=meta,
        )

    @property
    def input_points(self) -> np.ndarray:
        """(N, 3) coordinates in the input's own frame (``points + offset``)."""
        return self.points + self.offset

    def reset_labels(self) -> None:
        """Set every point back to unassigned."""
        self.cls[:] = PointClass.UNASSIGNED
        self.leaf_id[:] = -1
        self.plant_id[:] = -1


def coordinate_step(cloud: Cloud) -> np.ndarray:
    """Quantisation step of the stored input coordinates, per axis, in input units.

    Parameters
    ----------
    cloud : Cloud
        With the reader facts in ``meta``: ``las_scale`` (LAS/LAZ integer
        coordinates) or ``coord_dtype`` (the stored type of x, y, z).

    Returns
    -------
    (3,) ndarray of float
        The LAS scale; for float32 (or float16) coordinates the spacing of
        representable numbers at the largest magnitude of each axis (float32 at
        x = 500 000 is quantised to 1/32 unit, at y = 5 000 000 to 1/2 unit);
        1 for integer coordinates; 0 for float64 (exact for laiflow's purposes)
        and unknown types.
    """
    if cloud.meta.get("las_scale") is not None:
        return np.abs(np.asarray(cloud.meta["las_scale"], dtype=np.float64).reshape(3))
    name = cloud.meta.get("coord_dtype")
    try:
        dtype = np.dtype(name) if name else None
    except TypeError:
        dtype = None
    if dtype is None or len(cloud) == 0:
        return np.zeros(3)
    if dtype.kind in "iu":
        return np.ones(3)
    if dtype.kind != "f" or dtype.itemsize >= 8:
        return np.zeros(3)
    mag = np.abs(cloud.input_points).max(axis=0)
    return np.spacing(mag.astype(dtype)).astype(np.float64)
