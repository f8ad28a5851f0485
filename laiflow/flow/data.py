"""What flows between stages: the labelled cloud plus the products stages add."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from laiflow.cloud import Cloud

__all__ = ["FlowData", "GroundPlane", "Leaf", "Plant"]


@dataclass
class GroundPlane:
    """The soil plane in recentred input coordinates: ``normal @ x + offset = 0``.

    ``normal`` points towards the plants. ``found`` is False when the cloud has no
    ground and the plane is the fallback base (up direction through the lowest points).
    """

    normal: np.ndarray
    offset: float
    found: bool = True
    reason: str = ""

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of ``points`` (recentred input units) above the plane."""
        return points @ self.normal + self.offset


@dataclass
class Leaf:
    """One leaf instance. Coordinates are metric (``cloud.points * scale``)."""

    id: int
    plant_id: int = -1
    n_points: int = 0
    midrib_m: np.ndarray | None = None
    area_m2: float | None = None
    lattice_m: np.ndarray | None = None
    #: (R-1, C-1) bool: the lattice squares over the leaf (None: all); see area.som.
    lattice_cells: np.ndarray | None = None
    length_m: float | None = None
    max_width_m: float | None = None
    inclination_deg: float | None = None
    flags: list[str] = field(default_factory=list)
    #: The leaf's fitted frame, shared by the area and traits stages (``laiflow.stages.area.leaf_fit``).
    frame: Any = None


@dataclass
class Plant:
    """One plant: its stem base and aggregate traits (metric)."""

    id: int
    base_m: np.ndarray
    height_m: float | None = None
    leaf_area_m2: float | None = None
    n_leaves: int = 0


@dataclass
class FlowData:
    """The state a flow passes from stage to stage.

    Stages label rows of ``cloud`` and fill the products they declare in ``provides``.
    Metric quantities use the ``metric`` frame: recentred input axes times
    ``scale_m_per_unit``.
    """

    cloud: Cloud
    up: np.ndarray | None = None
    spacing: float | None = None
    ground: GroundPlane | None = None
    scale_m_per_unit: float = 1.0
    scale_source: str = "assumed metres (no --plant-height or --scale given)"
    clusters: np.ndarray | None = None
    stems: list[Any] | None = None
    skeletons: dict[int, Any] = field(default_factory=dict)
    leaves: dict[int, Leaf] = field(default_factory=dict)
    plants: dict[int, Plant] = field(default_factory=dict)
    estimators: dict[str, dict[str, Any]] = field(default_factory=dict)
    primary_area: str | None = None
    projected: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    provided: set[str] = field(default_factory=lambda: {"cloud"})
    #: Called in reverse order after the last stage (e.g. to carry labels of a downsampled
    #: cloud back to every input row).
    finalizers: list[Callable[[FlowData], FlowData]] = field(default_factory=list)

    @property
    def spacing_m(self) -> float:
        """Measured point spacing in metres."""
        if self.spacing is None:
            from laiflow.geometry._core.spacing import point_spacing

            self.spacing = point_spacing(self.cloud.points)
        return float(self.spacing) * self.scale_m_per_unit

    def metric(self, index: np.ndarray | slice | None = None) -> np.ndarray:
        """Metric coordinates of all points, or of ``index``."""
        pts = self.cloud.points if index is None else self.cloud.points[index]
        return pts * self.scale_m_per_unit

    def up_vector(self) -> np.ndarray:
        """Unit vector from the soil towards the plants, in input axes."""
        if self.ground is not None:
            return np.asarray(self.ground.normal, dtype=float)
        if self.up is not None:
            return np.asarray(self.up, dtype=float)
        return np.array([0.0, 0.0, 1.0])

    def heights_m(self, index: np.ndarray | slice | None = None) -> np.ndarray:
        """Metric height above the soil (or the fallback base)."""
        pts = self.cloud.points if index is None else self.cloud.points[index]
        if self.ground is None:
            return (pts @ self.up_vector()) * self.scale_m_per_unit
        return self.ground.heights(pts) * self.scale_m_per_unit
