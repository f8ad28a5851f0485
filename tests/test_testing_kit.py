"""The plugin author's kit: every built-in stage passes assert_stage_contract; broken ones fail clearly."""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable

import numpy as np
import pytest
from pydantic import ConfigDict

from laiflow import registry
from laiflow.cloud import Cloud, PointClass
from laiflow.flow.data import FlowData
from laiflow.stages.base import Stage, StageParams, param
from laiflow.stages.colour import ExcessGreen
from laiflow.synth.primitives import LeafSample
from laiflow.testing import assert_stage_contract, contract_problems, make_flow_data
from laiflow.testing.fixtures import PRIMITIVES, flow_data_factory, run_context, synthetic_leaf  # noqa: F401 (fixtures)


def raw_cloud() -> FlowData:
    """Soil and leaves, nothing labelled yet."""
    data = make_flow_data(("flat_strip", "disc"), n_points=800, soil_points=3000, rng=4).data
    data.cloud.reset_labels()
    return FlowData(cloud=data.cloud)


def segmented() -> FlowData:
    return make_flow_data(("flat_strip", "disc"), n_points=800, rng=5).data


def given_labels() -> FlowData:
    """Soil and leaves, unlabelled, with the leaf ids and classes as columns of the input (the measure flow's)."""
    c = make_flow_data(("flat_strip", "disc"), n_points=800, soil_points=3000, rng=4).data.cloud
    return FlowData(cloud=Cloud(c.points, fields={"leaf_id": c.leaf_id.copy(), "class": c.cls.copy()}))


def _needs(target: str) -> bool:
    """Whether ``module:attribute`` can be imported (other engineers' geometry may be missing)."""
    module, _, attr = target.partition(":")
    if importlib.util.find_spec(module) is None:
        return False
    return hasattr(importlib.import_module(module), attr)


# Stages that can run on a small synthetic input (the others are checked statically).
FACTORIES: dict[str, tuple[Callable[[], FlowData], str | None]] = {
    "voxel.downsample": (raw_cloud, None),
    "ground.ransac_plane": (raw_cloud, None),
    "ground.excess_green": (raw_cloud, None),
    "denoise.statistical_outlier": (raw_cloud, None),
    "denoise.radius_outlier": (raw_cloud, None),
    "area.som": (segmented, "laiflow.geometry.area.kohonen:kohonen_area"),
    "area.leaf_surface": (segmented, "laiflow.geometry.area.som:leaf_surface_area"),
    "area.allometric": (segmented, "laiflow.geometry.leaf.traits:allometric_area"),
    "area.flattened_delaunay": (segmented, "laiflow.geometry.leaf.outline:flattened_area"),
    "ground.given_labels": (given_labels, None),
    "segment.given_labels": (given_labels, None),
    "plants.given_labels": (segmented, None),
}


def builtin_stage_names() -> list[str]:
    names = [e.name for e in registry.entries().values() if e.distribution == "laiflow"]
    return sorted(set(names) | {"ground.excess_green"})


def load(name: str) -> type[Stage]:
    return ExcessGreen if name == "ground.excess_green" and name not in registry.entries() else registry.get_stage(name)


@pytest.mark.parametrize("name", builtin_stage_names())
def test_builtin_stage_follows_the_contract(name: str) -> None:
    cls = load(name)
    factory, module = FACTORIES.get(name, (None, None))
    if module is not None and not _needs(module):
        factory = None  # its geometry is not there yet: static checks only
    assert_stage_contract(cls, data_factory=factory)


@pytest.mark.parametrize("name", ["area.poisson_mesh", "area.ball_pivoting", "ground.csf"])
def test_first_party_plugin_follows_the_contract(name: str) -> None:
    if name not in registry.entries():
        pytest.skip(f"{registry.KNOWN_PROVIDERS[name]} is not installed")
    factory = segmented if name.startswith("area.") else raw_cloud
    assert_stage_contract(registry.get_stage(name), data_factory=factory)


class Good(Stage):
    name = "traits.good"
    version = "1.0"
    summary = "a well-behaved stage"
    provides = ("leaf_traits",)

    class Params(StageParams):
        k: int = param(3, "a count")

    def run(self, data: FlowData, ctx):  # type: ignore[no-untyped-def]
        noise = ctx.rng().random(len(data.cloud)) < 0.1
        data.cloud.cls[noise] = PointClass.NOISE
        return data


def _variant(**attrs: object) -> type[Stage]:
    return type("Broken", (Good,), dict(attrs))


class NoDescription(StageParams):
    k: int = param(3, "")


class NoDefault(StageParams):
    k: int


class Extras(Good.Params):
    model_config = ConfigDict(extra="allow", frozen=True)


def _unseeded(self, data, ctx):  # type: ignore[no-untyped-def]
    data.cloud.cls[np.random.default_rng().random(len(data.cloud)) < 0.5] = PointClass.NOISE
    return data


def _drops_rows(self, data, ctx):  # type: ignore[no-untyped-def]
    data.cloud.cls = data.cloud.cls[:-1]
    return data


def _returns_none_type(self, data, ctx):  # type: ignore[no-untyped-def]
    return 42


BROKEN = [
    (_variant(name="Traits.Good"), "is not 'family.name'"),
    (_variant(name="colour.good"), "family 'colour'"),
    (_variant(version=""), "version is empty"),
    (_variant(summary=" "), "summary is empty"),
    (_variant(summary="two\nlines"), "one"),
    (_variant(provides=("leaf_trait",)), "unknown product 'leaf_trait'"),
    (_variant(requires=("cloud", "soil")), "unknown product 'soil'"),
    (_variant(Params=NoDescription), "parameter 'k' has no description"),
    (_variant(Params=NoDefault), "parameter 'k' has no default"),
    (_variant(Params=Extras), "accepts unknown keys"),
    (_variant(run=_unseeded), "two runs with seed 0 differ in cls; draw every random number from ctx.rng()"),
    (_variant(run=_drops_rows), "changed the length of the label 'cls'"),
    (_variant(run=_returns_none_type), "returned int, not FlowData"),
    (int, "is not a subclass"),
]


@pytest.mark.parametrize("cls, expected", BROKEN, ids=[e for _, e in BROKEN])
def test_broken_stage_fails_with_a_clear_message(cls: type, expected: str) -> None:
    with pytest.raises(AssertionError) as info:
        assert_stage_contract(cls, data_factory=raw_cloud)
    msg = str(info.value)
    assert expected in msg
    assert msg.splitlines()[0].endswith("breaks the stage contract:")
    assert all(line.startswith("  - ") for line in msg.splitlines()[1:])


def test_good_stage_passes_and_problems_are_listed_together() -> None:
    assert contract_problems(Good, data_factory=raw_cloud) == []
    both = _variant(version="", summary="")
    assert len(contract_problems(both)) == 2


def test_synthetic_leaf_fixture(synthetic_leaf: LeafSample) -> None:
    assert synthetic_leaf.points.shape == (2000, 3)
    assert 0.005 < synthetic_leaf.area_m2 < 0.1
    assert synthetic_leaf.name in PRIMITIVES


def test_flow_data_factory_fixture(flow_data_factory, run_context) -> None:  # type: ignore[no-untyped-def]
    scene = flow_data_factory(["disc", "disc", "holed_strip"], n_points=500, rng=2)
    d = scene.data
    assert sorted(d.leaves) == [0, 1, 2]
    for i, leaf in d.leaves.items():
        rows = d.cloud.leaf_id == i
        assert rows.sum() == leaf.n_points == 500
        assert (d.cloud.cls[rows] == PointClass.LEAF).all()
        assert d.heights_m(rows).min() == pytest.approx(0.3)
    assert scene.truth_area_m2[0] == pytest.approx(np.pi * 0.1**2)
    assert {"ground", "scale", "leaves"} <= d.provided
    assert run_context.rng().integers(1 << 30) == run_context.rng().integers(1 << 30)
    with pytest.raises(ValueError, match="unknown primitive"):
        flow_data_factory(["square"])
