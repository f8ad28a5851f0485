"""No module of laiflow imports itself back, at module level or from inside a function.

The graph is read from the source (:mod:`laiflow.testing.imports`): a deferred import (inside
a function, e.g. to keep ``laiflow stages`` cheap) counts like any other, since it only hides
the cycle until the function runs. An import of ``a.b.c`` is an edge to ``a.b.c`` only.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import laiflow
from laiflow.testing.imports import ImportEdge, import_cycles, import_graph

REPO = Path(__file__).resolve().parents[1]
PACKAGES = [Path(laiflow.__file__).parent, *sorted(REPO.glob("plugins/*/src/*/__init__.py"))]


def _show(cycle: list[ImportEdge]) -> str:
    steps = [f"{e.source} -> {e.target} (line {e.line}{', in a function' if e.deferred else ''})" for e in cycle]
    return "import cycle:\n  " + "\n  ".join(steps)


@pytest.mark.parametrize("root", [p if p.is_dir() else p.parent for p in PACKAGES], ids=lambda p: p.name)
def test_no_import_cycle(root: Path) -> None:
    cycles = import_cycles(import_graph(root))
    assert not cycles, "\n".join(_show(c) for c in cycles)


def test_a_planted_cycle_is_found_and_shown(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from pkg.sub.b import B\n")  # a re-export is no cycle
    (pkg / "a.py").write_text("import pkg.sub.b\n")
    (pkg / "sub" / "b.py").write_text("B = 1\n\ndef f():\n    from pkg.c import C\n")
    (pkg / "c.py").write_text("from . import a\nC = 2\n")
    (pkg / "d.py").write_text("from pkg import a, c\n")  # imports the cycle, is not in it
    (cycle,) = import_cycles(import_graph(pkg))
    assert [(e.source, e.target, e.deferred) for e in cycle] == [
        ("pkg.a", "pkg.sub.b", False),
        ("pkg.sub.b", "pkg.c", True),
        ("pkg.c", "pkg.a", False),
    ]
    assert _show(cycle).splitlines()[2] == "  pkg.sub.b -> pkg.c (line 4, in a function)"
