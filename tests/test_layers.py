"""The layers of docs/design.md import only downwards (read from the source, imports inside functions too)."""

from __future__ import annotations

from pathlib import Path

import laiflow
from laiflow.testing.imports import import_graph

GRAPH = import_graph(Path(laiflow.__file__).parent)


def _imports(prefix: str, allowed: tuple[str, ...], *, within: str) -> list[str]:
    """Imports by modules under ``prefix`` of modules under ``within`` other than ``allowed``."""
    return [
        f"{e.source} line {e.line}: imports {e.target}"
        for src, edges in GRAPH.items()
        if src == prefix or src.startswith(prefix + ".")
        for e in edges
        if (e.target == within or e.target.startswith(within + ".")) and e.target not in allowed
    ]


def test_stages_import_no_other_stage_module():
    # what two stages share lives in laiflow.flow (FlowData's methods) or laiflow.geometry
    assert _imports("laiflow.stages", ("laiflow.stages.base",), within="laiflow.stages") == []


def test_the_flow_layer_imports_no_stage_module():
    assert _imports("laiflow.flow", ("laiflow.stages.base",), within="laiflow.stages") == []


def test_geometry_imports_only_geometry_errors_and_the_cloud():
    # pure functions on arrays: no flow, stage, I/O or report type reaches them
    below = ("laiflow.geometry", "laiflow.errors", "laiflow.cloud")
    assert [
        f"{e.source} line {e.line}: imports {e.target}"
        for src, edges in GRAPH.items()
        if src.startswith("laiflow.geometry")
        for e in edges
        if not any(e.target == b or e.target.startswith(b + ".") for b in below)
    ] == []
