"""What flows between stages: the labelled cloud plus the products stages add."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from laiflow.cloud import Cloud, PointClass

if TYPE_CHECKING:  # pragma: no cover - geometry is imported where it computes
    from laiflow.geometry.leaf.outline import LeafFit
    from laiflow.geometry.plants.stems import RejectedColumn, Stem
    from laiflow.geometry.skeleton.level_sets import Skeleton

__all__ = ["ClusterSkeleton", "FlowData", "GroundPlane", "Leaf", "LeafFitCache", "Plant", "Pot", "RowsById"]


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

    @classmethod
    def given(cls, plane: tuple[float, float, float, float]) -> GroundPlane:
        """The plane ``(nx, ny, nz, offset)`` of ``RunOptions.soil_plane``, which a ground stage takes as the soil."""
        *normal, offset = plane
        return cls(
            np.asarray(normal, float), float(offset), True, "soil at the stem foot (a pot's rim), found by a first pass"
        )

    def coefficients(self) -> tuple[float, float, float, float]:
        """``(nx, ny, nz, offset)``, the form of ``RunOptions.soil_plane``."""
        nx, ny, nz = (float(x) for x in np.asarray(self.normal, float))
        return nx, ny, nz, float(self.offset)


@dataclass(frozen=True)
class Pot:
    """The pot the plants stand in, found by ``plants.stems``: the soil is at its rim, not below.

    Attributes
    ----------
    plane : GroundPlane
        The soil through the lowest stem foot (the pot's rim), recentred input units;
        :func:`laiflow.run` runs the flow again with it as ``RunOptions.soil_plane``.
    n_points : int
        Points below the foot (the pot's wall and bottom) that this pass had cut into
        leaves and ``plants.stems`` gave to the ground.
    """

    plane: GroundPlane
    n_points: int


@dataclass(frozen=True)
class LeafFitCache:
    """A leaf's fitted frame and the fingerprint of what it was fitted to (see :meth:`Leaf.fit`).

    Attributes
    ----------
    key : tuple
        ``(points.shape, digest, every_point)``: a blake2b digest of the points and the midrib, and
        whether the frame's surface was fitted on every working-set point.
    fit : LeafFit
        The frame fitted to them.
    """

    key: tuple[tuple[int, ...], bytes, bool]
    fit: LeafFit


@dataclass(frozen=True)
class ClusterSkeleton:
    """The skeleton of one Euclidean cluster (``skeleton.*``), read by ``segment.*``.

    Attributes
    ----------
    rows : (K,) ndarray of int
        The cluster's rows of ``FlowData.cloud``, ascending.
    skeleton : Skeleton
        Its skeleton, in metric coordinates (``FlowData.metric(rows)``).
    """

    rows: np.ndarray
    skeleton: Skeleton


@dataclass
class Leaf:
    """One leaf instance. Coordinates are metric (``cloud.points * scale``)."""

    id: int
    plant_id: int = -1
    n_points: int = 0
    midrib_m: np.ndarray | None = None
    area_m2: float | None = None
    #: Bounds of ``area_m2`` at ``metrics["interval_level"]`` (``uncertainty.*``; None without).
    area_lo_m2: float | None = None
    area_hi_m2: float | None = None
    lattice_m: np.ndarray | None = None
    #: (R-1, C-1) bool: the lattice squares over the leaf (None: all); see area.leaf_surface.
    lattice_cells: np.ndarray | None = None
    length_m: float | None = None
    max_width_m: float | None = None
    inclination_deg: float | None = None
    flags: list[str] = field(default_factory=list)
    #: The leaf's fitted frame, shared by the area and traits stages (:meth:`fit`).
    fit_cache: LeafFitCache | None = None

    def fit(
        self, points: np.ndarray, *, rng: np.random.Generator | int | None = 0, every_point: bool = True
    ) -> LeafFit:
        """The leaf's frame (:class:`~laiflow.geometry.leaf.outline.LeafFit`), fitted once per leaf and kept on it.

        Every area estimator and the traits stage of a flow measure the same
        leaf frame: the first stage to ask fits it (seeded by its ``rng``, which
        only matters without a midrib), the others get it back as long as the
        leaf's points and midrib are the same (a fingerprint of both is kept
        with it). ``every_point`` (the default) fits the frame's surface on every
        point of the working set; false fits it on its even subset
        (``fit_once(per_knot=FIT_POINTS_PER_KNOT)``: 1.7 ms less a leaf, a second
        random draw that moves a leaf's area by a median 0.9 %).
        """
        from laiflow.geometry.leaf.fit import FIT_POINTS_PER_KNOT
        from laiflow.geometry.leaf.outline import fit_once

        pts = np.ascontiguousarray(points, dtype=np.float64)
        h = hashlib.blake2b(pts.tobytes(), digest_size=16)
        if self.midrib_m is not None:
            h.update(np.ascontiguousarray(self.midrib_m, dtype=np.float64).tobytes())
        key = (pts.shape, h.digest(), bool(every_point))
        if self.fit_cache is not None and self.fit_cache.key == key:
            return self.fit_cache.fit
        fit = fit_once(pts, midrib=self.midrib_m, rng=rng, per_knot=None if every_point else FIT_POINTS_PER_KNOT)
        self.fit_cache = LeafFitCache(key, fit)
        return fit


@dataclass
class Plant:
    """One plant: its stem base and aggregate traits (metric)."""

    id: int
    base_m: np.ndarray
    height_m: float | None = None
    leaf_area_m2: float | None = None
    #: Bounds of ``leaf_area_m2`` (``uncertainty.*``; None without).
    leaf_area_lo_m2: float | None = None
    leaf_area_hi_m2: float | None = None
    n_leaves: int = 0


class RowsById:
    """The rows holding each value of a per-row id label (``leaf_id``, ...), from one stable sort.

    Parameters
    ----------
    ids : (N,) ndarray of int
        One id per row.
    """

    def __init__(self, ids: np.ndarray) -> None:
        self.order = np.argsort(ids, kind="stable")
        self.sorted_ids = ids[self.order]

    def span(self, value: int) -> tuple[int, int]:
        """Positions ``[lo, hi)`` of ``value`` in the sorted ids: its rows are ``order[lo:hi]``.

        Searched in the array's own dtype: a list of Python ints would cast the
        whole array on every call (O(N) per leaf: 1.4 ms at 2.7 M points, which
        made the per-leaf stages grow with N x leaves on a field).
        """
        lo, hi = np.searchsorted(self.sorted_ids, np.array([value, value + 1], dtype=self.sorted_ids.dtype))
        return int(lo), int(hi)

    def __call__(self, value: int) -> np.ndarray:
        """(K,) ndarray of int: the rows holding ``value``, ascending."""
        lo, hi = self.span(value)
        return self.order[lo:hi]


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
    #: Set by ``plants.stems`` when the plants stand in a pot whose bottom was taken for the soil.
    pot: Pot | None = None
    #: Every plant's stem (``plants.stems``' and ``skeleton.*``'s, see :meth:`scene_stems`).
    stems: list[Stem] | None = None
    #: Columns on the soil that :meth:`scene_stems` did not take for stems, and why.
    rejected_stems: list[RejectedColumn] = field(default_factory=list)
    #: The skeleton of each cluster, by cluster id (``skeleton.*``).
    skeletons: dict[int, ClusterSkeleton] = field(default_factory=dict)
    leaves: dict[int, Leaf] = field(default_factory=dict)
    plants: dict[int, Plant] = field(default_factory=dict)
    estimators: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: The area stages that ran, by id (``uncertainty.*`` runs the primary one again on parts of a leaf).
    estimator_stages: dict[str, Any] = field(default_factory=dict)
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

    def plant_mask(self) -> np.ndarray:
        """Rows still candidates for plant material: not ground, not noise."""
        c = self.cloud.cls
        return (c != PointClass.GROUND) & (c != PointClass.NOISE)

    def metric_plane(self) -> tuple[np.ndarray, float]:
        """(up, offset) of the soil or the ground stage's base, metric: height = x_m @ up + offset.

        Without a ground stage, the base through the stem foot of the non-noise points
        (:func:`laiflow.geometry.ground.foot.fallback_base`, the rule every stage uses).
        """
        up = self.up_vector()
        if self.ground is not None:
            return up, float(self.ground.offset) * self.scale_m_per_unit
        from laiflow.geometry.ground.foot import fallback_base

        return up, fallback_base(self.metric(self.cloud.cls != PointClass.NOISE), up=up, spacing=self.spacing_m).offset

    def cluster_rows(self) -> list[np.ndarray]:
        """Row indices of every cluster, largest first."""
        cl = self.clusters
        if cl is None:
            return []
        order = np.argsort(cl, kind="stable")
        sc = cl[order]
        start = np.searchsorted(sc, 0)  # rows of no cluster (-1) come first
        bounds = np.flatnonzero(np.diff(sc[start:])) + 1  # where the id changes, in order[start:]
        return [g for g in np.split(order[start:], bounds) if len(g)]

    def leaf_rows(self) -> RowsById:
        """The rows of each leaf id (``leaf_rows()(leaf.id)``), from one sort of ``cloud.leaf_id``."""
        return RowsById(self.cloud.leaf_id)

    def scene_stems(self) -> list[Stem]:
        """Stems of every plant standing on the soil, found once per run and shared."""
        from laiflow.geometry.plants.stems import find_stems

        if self.stems is None:
            up, offset = self.metric_plane()
            rows = self.clusters >= 0 if self.clusters is not None else self.cloud.cls != PointClass.NOISE
            self.rejected_stems = []
            self.stems = find_stems(
                self.metric(rows), up=up, offset=offset, spacing=self.spacing_m, rejected=self.rejected_stems
            )
        return self.stems
