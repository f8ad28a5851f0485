"""The plugin author's testing kit.

- :func:`assert_stage_contract`: one call checks a stage class against the contract of
  :mod:`laiflow.stages.base` (and that it is deterministic for a seed);
- :mod:`laiflow.testing.fixtures`: synthetic leaves with known area and ready-made
  :class:`~laiflow.flow.data.FlowData`, as plain functions and as pytest fixtures;
- :mod:`laiflow.testing.plugin`: the pytest plugin (entry point ``pytest11``) that makes
  the fixtures ``synthetic_leaf``, ``flow_data_factory`` and ``run_context`` available
  in any test suite of an environment where laiflow is installed.
"""

from __future__ import annotations

from laiflow.testing.contract import assert_stage_contract, contract_problems
from laiflow.testing.fixtures import PRIMITIVES, LeafScene, make_flow_data, make_run_context

__all__ = [
    "PRIMITIVES",
    "LeafScene",
    "assert_stage_contract",
    "contract_problems",
    "make_flow_data",
    "make_run_context",
]
