"""Synthetic inputs with known answers for testing stages: plain functions and pytest fixtures.

The pytest fixtures (registered by :mod:`laiflow.testing.plugin`):

- ``synthetic_leaf``: parametrised over :data:`PRIMITIVES`; a
  :class:`~laiflow.synth.primitives.LeafSample` (``points`` in metres, exact ``area_m2``);
- ``flow_data_factory``: :func:`make_flow_data`, to build a :class:`FlowData` with
  labelled leaves (and soil) from primitives;
- ``run_context``: a quiet :class:`RunContext` with seed 0.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest

from laiflow.cloud import Cloud, PointClass
from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData, GroundPlane, Leaf, Plant
from laiflow.synth import primitives as P

__all__ = [
    "PRIMITIVES",
    "LeafScene",
    "flow_data_factory",
    "make_flow_data",
    "make_run_context",
    "run_context",
    "synthetic_leaf",
]

#: Leaf primitives with exactly known one-sided area, by name: ``make(rng, n_points)``.
PRIMITIVES: dict[str, Callable[..., P.LeafSample]] = {
    "flat_strip": lambda rng, n: P.flat_strip(n_points=n, rng=rng),
    "disc": lambda rng, n: P.disc(n_points=n, rng=rng),
    "bent_strip": lambda rng, n: P.bent_strip(n_points=n, rng=rng),
    "folded_strip": lambda rng, n: P.folded_strip(n_points=n, rng=rng),
    "holed_strip": lambda rng, n: P.holed_strip(n_points=n, rng=rng),
    "maize_blade": lambda rng, n: P.maize_blade(n_points=n, rng=rng),
}

SOIL_RGB = (0.45, 0.35, 0.25)
LEAF_RGB = (0.22, 0.50, 0.15)


@dataclass
class LeafScene:
    """A ready :class:`FlowData` and its truth.

    Attributes
    ----------
    data : FlowData
        Leaves labelled (class leaf, ``leaf_id`` = ``plant_id`` = index), soil labelled
        ground, ``ground`` the plane z = 0, metric (scale 1), products ``ground``,
        ``scale``, ``leaves`` and ``plants`` provided.
    truth_area_m2 : dict of int to float
        One-sided area of each leaf.
    samples : list of LeafSample
        The primitives, in leaf-id order (points before placing).
    offsets : (L, 3) ndarray of float, metres
        Where each leaf was moved to.
    """

    data: FlowData
    truth_area_m2: dict[int, float]
    samples: list[P.LeafSample] = field(default_factory=list)
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def make_flow_data(
    primitives: Sequence[str] = ("flat_strip", "disc", "maize_blade"),
    *,
    n_points: int = 1500,
    soil_points: int = 2000,
    height_m: float = 0.3,
    colours: bool = True,
    rng: np.random.Generator | int | None = 0,
) -> LeafScene:
    """A FlowData with one labelled leaf per primitive, side by side above flat soil.

    Parameters
    ----------
    primitives : sequence of str
        Names from :data:`PRIMITIVES` (repeats allowed).
    n_points : int
        Points per leaf.
    soil_points : int
        Soil points (z = 0 under the leaves); 0 for none.
    height_m : float
        Height of the leaves above the soil, metres.
    colours : bool
        Give the cloud RGB (brown soil, green leaves).
    rng : Generator or int or None
        Seeds every primitive and the soil.

    Returns
    -------
    LeafScene
    """
    unknown = [p for p in primitives if p not in PRIMITIVES]
    if unknown:
        raise ValueError(f"unknown primitive(s) {unknown}; choose from {', '.join(PRIMITIVES)}")
    gen = np.random.default_rng(rng)
    samples = [PRIMITIVES[name](gen, n_points) for name in primitives]
    offsets, chunks, x = [], [], 0.0
    for s in samples:
        lo, hi = s.points.min(axis=0), s.points.max(axis=0)
        off = np.array([x - lo[0], -0.5 * (lo[1] + hi[1]), height_m - lo[2]])
        offsets.append(off)
        chunks.append(s.points + off)
        x += float(hi[0] - lo[0]) + 0.2
    leaf_pts = np.concatenate(chunks) if chunks else np.zeros((0, 3))
    lo, hi = (leaf_pts.min(axis=0), leaf_pts.max(axis=0)) if len(leaf_pts) else (np.zeros(3), np.ones(3))
    soil = np.column_stack(
        [
            gen.uniform(lo[0] - 0.1, hi[0] + 0.1, soil_points),
            gen.uniform(lo[1] - 0.1, hi[1] + 0.1, soil_points),
            np.zeros(soil_points),
        ]
    )
    pts = np.concatenate([leaf_pts, soil])
    n_leaf = len(leaf_pts)
    col = None
    if colours:
        col = np.where((np.arange(len(pts)) < n_leaf)[:, None], LEAF_RGB, SOIL_RGB).astype(float)
    cloud = Cloud(pts, colors=col)
    ids = np.repeat(np.arange(len(samples)), [len(s.points) for s in samples]).astype(np.int32)
    cloud.cls[:n_leaf] = PointClass.LEAF
    cloud.leaf_id[:n_leaf] = ids
    cloud.plant_id[:n_leaf] = ids
    cloud.cls[n_leaf:] = PointClass.GROUND
    data = FlowData(cloud=cloud, scale_m_per_unit=1.0, scale_source="synthetic, metres")
    data.ground = GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, soil_points > 0, "synthetic flat soil")
    for i, (s, off) in enumerate(zip(samples, offsets)):
        midrib = None if s.midrib is None else s.midrib + off
        data.leaves[i] = Leaf(i, plant_id=i, n_points=len(s.points), midrib_m=midrib)
        data.plants[i] = Plant(i, base_m=np.array([off[0], 0.0, 0.0]), n_leaves=1)
    data.provided |= {"ground", "scale", "leaves", "plants"}
    truth = {i: float(s.area_m2) for i, s in enumerate(samples)}
    return LeafScene(data, truth, samples, np.asarray(offsets).reshape(-1, 3))


def make_run_context(seed: int = 0, *, stage_id: str = "test", **options: object) -> RunContext:
    """A RunContext without progress bars; ``options`` are :class:`RunOptions` fields."""
    return RunContext(options=RunOptions(seed=seed, progress=False, **options), stage_id=stage_id)  # type: ignore[arg-type]


@pytest.fixture(params=list(PRIMITIVES))
def synthetic_leaf(request: pytest.FixtureRequest) -> P.LeafSample:
    """Each leaf primitive in turn (2000 points, seed from its name), with exact area."""
    name = request.param
    return PRIMITIVES[name](sum(map(ord, name)), 2000)


@pytest.fixture
def flow_data_factory() -> Callable[..., LeafScene]:
    """:func:`make_flow_data`: ``flow_data_factory(["disc", "maize_blade"], rng=3)``."""
    return make_flow_data


@pytest.fixture
def run_context() -> RunContext:
    """A quiet RunContext with seed 0."""
    return make_run_context(0)
