"""One home per name inside laiflow/: read from the source (ast), nothing is imported.

* a module's ``__all__`` lists only names it defines itself (re-exports belong in a
  package's ``__init__.py``, and in the deprecated shim ``laiflow/geometry/spacing.py``);
* no two modules (``__init__.py`` files aside) export the same name;
* no module imports an underscore name from another module (``from x import _y``): a
  helper two modules share gets a public name in a sensible home.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "laiflow"
#: Modules whose ``__all__`` may re-export: the deprecated homes kept for one release.
SHIMS = {"geometry/spacing.py", "stages/_common.py"}


def _modules(root: Path) -> dict[str, ast.Module]:
    return {
        p.relative_to(root).as_posix(): ast.parse(p.read_text(encoding="utf-8")) for p in sorted(root.rglob("*.py"))
    }


def _exports(tree: ast.Module) -> list[str] | None:
    """The string entries of a top-level ``__all__ = [...]`` (None without one)."""
    for node in tree.body:
        targets = (
            node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        )
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets) and node.value is not None:
            return [e.value for e in getattr(node.value, "elts", []) if isinstance(e, ast.Constant)]
    return None


def _defined(tree: ast.Module) -> set[str]:
    """Names bound at module level by a def, a class or an assignment (not by an import)."""
    out: set[str] = set()
    body = list(tree.body)
    for node in body:
        if isinstance(node, (ast.If, ast.Try)):  # e.g. ``try: __version__ = ... except ...: __version__ = ...``
            body += node.body + node.orelse + getattr(node, "finalbody", [])
            body += [n for h in getattr(node, "handlers", []) for n in h.body]
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                out |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
    return out


def layout_problems(root: Path = PACKAGE) -> list[str]:
    """Every breach of the three rules in the package at `root`, one line each."""
    problems: list[str] = []
    homes: dict[str, list[str]] = defaultdict(list)
    for rel, tree in _modules(root).items():
        exported = _exports(tree)
        package_init = rel.endswith("__init__.py")
        if exported is not None and not package_init:
            for name in exported:
                homes[name].append(rel)
            if rel not in SHIMS:
                problems += [
                    f"{rel}: __all__ lists {name!r}, which it does not define (re-export it from a package's "
                    "__init__.py, or define it here)"
                    for name in exported
                    if name not in _defined(tree)
                ]
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                source = "." * node.level + (node.module or "")
                problems += [
                    f"{rel}:{node.lineno}: imports the private {a.name!r} from {source} (give it a public name)"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    for name, where in sorted(homes.items()):
        own = [w for w in where if w not in SHIMS]
        if len(own) > 1:
            problems.append(f"{name!r} is exported by {len(own)} modules ({', '.join(own)}); keep one home")
    return problems


def test_every_name_has_one_home():
    problems = layout_problems()
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        (
            {"a.py": "from laiflow.b import thing\n__all__ = ['thing']\n", "b.py": "thing = 1\n__all__ = ['thing']\n"},
            "a.py: __all__ lists 'thing', which it does not define",
        ),
        (
            {"a.py": "def f(): ...\n__all__ = ['f']\n", "b.py": "def f(): ...\n__all__ = ['f']\n"},
            "'f' is exported by 2 modules (a.py, b.py)",
        ),
        (
            {"a.py": "from laiflow.b import _helper\n", "b.py": "def _helper(): ...\n"},
            "a.py:1: imports the private '_helper'",
        ),
    ],
)
def test_a_planted_violation_is_caught(tmp_path, files, expected):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "__init__.py").write_text("from laiflow.b import thing\n__all__ = ['thing']\n")  # allowed
    problems = layout_problems(tmp_path)
    assert any(expected in p for p in problems), problems
    assert not any(p.startswith("__init__.py") for p in problems)
