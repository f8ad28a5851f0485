"""How the test suites are laid out: what tests share lives in laiflow.testing, and tests use laiflow's public names.

Read from the source with ast (imports inside test functions too), for laiflow's suite and
the first-party plugins' suites.

- No test module imports another test module (``from test_skeleton import plant``): pytest
  puts each test folder on ``sys.path``, so it works only when the other module happens to
  sit there, and a helper kept in a test module is invisible to plugin authors. Shared
  shapes and helpers live in :mod:`laiflow.testing` (``laiflow.testing.shapes``).
- No test uses an underscore name of laiflow: not imported (``from laiflow.x import _y``),
  not as an attribute of a laiflow module (``mod._y``, ``monkeypatch.setattr(mod, "_y")``,
  ``monkeypatch.setattr("laiflow.x._y", ...)``), not from an underscore module. A kernel a
  test checks against a reference has a public name in its module. ``laiflow.geometry._core``
  is the one underscore package allowed: geometry's shared helpers, each subpackage's, with a
  public ``__all__`` (its underscore says it is no step of the paper).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from laiflow.testing.imports import import_edges

REPO = Path(__file__).resolve().parents[1]
SUITES = [REPO / "tests", *sorted(REPO.glob("plugins/*/tests"))]
PACKAGES = ("laiflow", "laiflow_csf", "laiflow_poisson")
ALLOWED_PRIVATE_PACKAGES = ("laiflow.geometry._core",)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _ours(module: str) -> bool:
    return module.split(".")[0] in PACKAGES


def _private_module(module: str) -> bool:
    if any(module == a or module.startswith(a + ".") for a in ALLOWED_PRIVATE_PACKAGES):
        return False
    return any(_private(part) for part in module.split("."))


def layout_problems(path: Path, test_modules: set[str]) -> list[str]:
    """Every import of a test module and every use of an underscore name of our packages in ``path``."""
    where = path.relative_to(path.parents[1]) if path.is_relative_to(REPO) else path
    out = []
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for e in import_edges(path, path.stem):
        parts = e.target.split(".")
        if parts[0] in test_modules or (parts[0] == "tests" and len(parts) > 1):
            out.append(f"{where}:{e.line}: imports the test module {e.target}; move what it shares to laiflow.testing")
        if _ours(e.target):
            if _private_module(e.target):
                out.append(f"{where}:{e.line}: imports from the private module {e.target}")
            for n in e.names:
                if _private(n):
                    out.append(f"{where}:{e.line}: imports the private name {e.target}.{n}")
    # names bound to our modules: import a.b as m, from a import b (a module), import a.b (root a)
    modules: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _ours(a.name):
                    modules.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.module and _ours(node.module):
            for a in node.names:
                modules.add(a.asname or a.name)  # a class or function too: its _attributes are private as well
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            root = node.value
            while isinstance(root, ast.Attribute):
                root = root.value
            if isinstance(root, ast.Name) and root.id in modules:
                out.append(f"{where}:{node.lineno}: uses the private name {ast.unparse(node)}")
        elif isinstance(node, ast.Call) and isinstance(node.func, (ast.Attribute, ast.Name)):
            fname = node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id
            if fname not in ("setattr", "delattr", "getattr"):
                continue
            args = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            first = node.args[0] if node.args else None
            if isinstance(first, ast.Name) and first.id in modules and args and _private(args[0]):
                out.append(f"{where}:{node.lineno}: {fname} of the private name {first.id}.{args[0]}")
            elif args and _ours(args[0]) and any(_private(p) for p in args[0].split(".")):
                out.append(f"{where}:{node.lineno}: {fname} of the private name {args[0]}")
    return out


def _test_files() -> list[Path]:
    return sorted(p for suite in SUITES for p in suite.glob("*.py"))


TEST_MODULES = {p.stem for p in _test_files()}


@pytest.mark.parametrize("path", _test_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_tests_share_through_laiflow_testing_and_use_public_names(path: Path) -> None:
    problems = layout_problems(path, TEST_MODULES)
    assert problems == [], "\n".join(problems)


PLANTED = """
import laiflow.geometry.filters.clusters as cluster
from laiflow.geometry.leaf.model import _quantile, LeafFrame
from laiflow.stages import _common
from laiflow.stages._common import require_points
from laiflow.geometry._core.spacing import point_spacing
from test_skeleton import plant


def test_x(monkeypatch):
    from test_geometry_scene import same_partition

    monkeypatch.setattr(cluster, "_SLAB_POINTS", 1)
    monkeypatch.setattr("laiflow.stages.area._map_leaves", None)
    cluster._cell_pieces(1, 2, 3, 4)
    LeafFrame._curve
    laiflow.__version__
"""


def test_the_checks_find_every_kind_of_breach(tmp_path: Path) -> None:
    path = tmp_path / "test_planted.py"
    path.write_text(PLANTED)
    got = layout_problems(path, TEST_MODULES | {"test_planted"})
    expected = [
        "imports the private name laiflow.geometry.leaf.model._quantile",
        "imports the private name laiflow.stages._common",
        "imports from the private module laiflow.stages._common",
        "imports the test module test_skeleton",
        "imports the test module test_geometry_scene",
        "setattr of the private name cluster._SLAB_POINTS",
        "setattr of the private name laiflow.stages.area._map_leaves",
        "uses the private name cluster._cell_pieces",
        "uses the private name LeafFrame._curve",
    ]
    for text in expected:
        assert any(text in p for p in got), (text, got)
    assert len(got) == len(expected), got  # nothing about _core, LeafFrame itself or __version__
