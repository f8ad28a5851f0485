"""pytest plugin of laiflow (entry point ``pytest11``: ``laiflow = "laiflow.testing.plugin"``).

Installing laiflow makes these fixtures available to every test suite in the environment:
``synthetic_leaf``, ``flow_data_factory``, ``run_context`` (see
:mod:`laiflow.testing.fixtures`).
"""

from __future__ import annotations

# pytest finds the fixtures among this module's names; their home (and export) is fixtures.py
from laiflow.testing.fixtures import flow_data_factory, run_context, synthetic_leaf  # noqa: F401
