"""A stage that works on other rows says so (``Stage.changes_rows``); runner and contract hold it to its finalizer."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from laiflow.cloud import Cloud
from laiflow.errors import StageFailure
from laiflow.flow.data import FlowData
from laiflow.flow.runner import run_flow
from laiflow.flow.spec import Flow, FlowStage
from laiflow.stages.base import Stage
from laiflow.testing import contract_problems, make_flow_data


def _every_other_row(data: FlowData) -> Cloud:
    c = data.cloud
    return replace(
        c, points=c.points[::2], row_index=c.row_index[::2], fields={}, colors=None, normals=None, meta=dict(c.meta)
    )


def _restore(full: Cloud):
    def finish(data: FlowData) -> FlowData:
        # every input row takes the labels of the kept row before it
        src = np.arange(len(full)) // 2
        out = replace(full, fields=dict(full.fields), meta=dict(full.meta))
        out.cls[:], out.leaf_id[:], out.plant_id[:] = (
            data.cloud.cls[src],
            data.cloud.leaf_id[src],
            data.cloud.plant_id[src],
        )
        data.cloud = out
        return data

    return finish


class Thin(Stage):
    """Works on every other row (a denoise stage, not voxel.*) and labels the input rows at the end."""

    name = "denoise.every_other"
    version = "1.0"
    summary = "keeps every other row until the end"
    changes_rows = True

    def run(self, data, ctx):  # type: ignore[no-untyped-def]
        full = data.cloud
        data.cloud = _every_other_row(data)
        data.finalizers.append(_restore(full))
        return data


class Forgetful(Thin):
    """Declares changes_rows but registers no finalizer."""

    def run(self, data, ctx):  # type: ignore[no-untyped-def]
        data.cloud = _every_other_row(data)
        return data


class Undeclared(Thin):
    """Changes the rows without declaring it."""

    changes_rows = False


def _raw() -> FlowData:
    data = make_flow_data(("disc",), n_points=400, soil_points=600, rng=1).data
    data.cloud.reset_labels()
    return FlowData(cloud=data.cloud)


def _run(cls: type[Stage]):
    flow = Flow("t", "", [FlowStage(0, cls.name, cls.name, [], cls())], "test", "0")
    return run_flow(flow, _raw().cloud)


def test_a_declared_stage_of_any_family_may_work_on_other_rows():
    data, _, _ = _run(Thin)
    assert len(data.cloud) == len(data.cloud.cls) == len(_raw().cloud)


def test_the_runner_refuses_rows_changed_without_a_finalizer_or_undeclared():
    with pytest.raises(StageFailure, match=r"denoise.every_other changed the cloud's rows \(1000 -> 500"):
        _run(Forgetful)
    with pytest.raises(StageFailure, match=r"broke the per-point label 'cls'.*declares changes_rows = True"):
        _run(Undeclared)


def test_the_contract_checks_the_rows_after_the_finalizers():
    assert contract_problems(Thin, data_factory=_raw) == []
    assert any("after the finalizers" in p for p in contract_problems(Forgetful, data_factory=_raw))
    assert any("a stage never drops rows" in p for p in contract_problems(Undeclared, data_factory=_raw))
    odd = type("Odd", (Thin,), {"changes_rows": "yes"})
    assert contract_problems(odd) == ["changes_rows is 'yes'; set it to True or False"]
