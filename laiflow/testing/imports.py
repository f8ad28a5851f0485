"""Read what the modules of a package import, without importing them (:mod:`ast`).

Every ``import`` statement counts: at module level, inside functions (deferred imports)
and under ``if TYPE_CHECKING:``. Layer rules and the import-cycle check of laiflow's own
test suite are written with it; a plugin can check its own package the same way.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ImportEdge", "import_cycles", "import_edges", "import_graph", "package_modules"]


@dataclass(frozen=True)
class ImportEdge:
    """One imported module of one ``import`` statement.

    Attributes
    ----------
    source : str
        Dotted name of the importing module.
    target : str
        Dotted name of the imported module: for ``from a.b import c`` it is ``a.b.c`` when
        ``c`` is a module of the package, else ``a.b``.
    names : tuple of str
        The names the statement takes from ``target`` (empty for ``import a.b``).
    line : int
        Line of the statement in the source file.
    deferred : bool
        The statement is inside a function (it runs when the function is called).
    """

    source: str
    target: str
    names: tuple[str, ...]
    line: int
    deferred: bool


def package_modules(root: Path, package: str | None = None) -> dict[str, Path]:
    """Every module of the package in folder ``root``, by dotted name.

    Parameters
    ----------
    root : Path
        The package's folder (holding its ``__init__.py``).
    package : str, optional
        Its dotted name (default: the folder's name).

    Returns
    -------
    dict of str to Path
        ``package.sub.module`` to its file; a package's own name maps to its ``__init__.py``.
    """
    root = Path(root)
    package = package or root.name
    out: dict[str, Path] = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join([package, *parts])] = path
    return out


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute dotted name of a ``from <level dots><name> import ...`` in ``module``."""
    if level == 0:
        return name or ""
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def import_edges(path: Path, module: str, *, known: set[str] | None = None) -> list[ImportEdge]:
    """Every module the file ``path`` (module ``module``) imports, statement by statement.

    Parameters
    ----------
    path : Path
        The source file.
    module : str
        Its dotted module name (``pkg`` for ``pkg/__init__.py``).
    known : set of str, optional
        Dotted names of the modules that exist: ``from a import b`` is an import of the module
        ``a.b`` when it is one of them (default: only ``a``).

    Returns
    -------
    list of ImportEdge
        In source order.
    """
    known = known or set()
    is_package = Path(path).name == "__init__.py"
    tree = ast.parse(Path(path).read_text(encoding="utf-8"), filename=str(path))
    out: list[ImportEdge] = []

    def visit(node: ast.AST, deferred: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = deferred or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for alias in child.names:
                    out.append(ImportEdge(module, alias.name, (), child.lineno, deferred))
            elif isinstance(child, ast.ImportFrom):
                base = _resolve(module, is_package, child.level, child.module)
                plain: list[str] = []
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    if sub in known:
                        out.append(ImportEdge(module, sub, (), child.lineno, deferred))
                    else:
                        plain.append(alias.name)
                if plain:
                    out.append(ImportEdge(module, base, tuple(plain), child.lineno, deferred))
            visit(child, inner)

    visit(tree, False)
    return out


def import_graph(root: Path, package: str | None = None) -> dict[str, list[ImportEdge]]:
    """The imports between the modules of the package in folder ``root``.

    Returns
    -------
    dict of str to list of ImportEdge
        For every module of the package, its imports of other modules of the package.
        An import of ``a.b.c`` is an edge to ``a.b.c`` only: that Python also runs the
        ``__init__`` of ``a`` and ``a.b`` first is not counted (else every package that
        re-exports its submodules would be a cycle with each of them).
    """
    modules = package_modules(root, package)
    known = set(modules)
    return {
        name: [e for e in import_edges(path, name, known=known) if e.target in known and e.target != name]
        for name, path in modules.items()
    }


def import_cycles(graph: dict[str, list[ImportEdge]]) -> list[list[ImportEdge]]:
    """One import cycle through every group of modules that import each other.

    Parameters
    ----------
    graph : dict of str to list of ImportEdge
        As :func:`import_graph` returns.

    Returns
    -------
    list of list of ImportEdge
        One cycle per strongly connected group of modules (Tarjan), as the edges that close
        it: ``cycle[i].target == cycle[i + 1].source`` and the last edge's target is the
        first's source. Empty when the imports form no cycle.
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def connect(v: str) -> None:  # recursive Tarjan; a package's import depth is small
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for e in graph.get(v, []):
            w = e.target
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    cycles = []
    for group in groups:
        members = set(group)
        # shortest way back to the group's first module, breadth first inside the group
        start = group[0]
        prev: dict[str, ImportEdge] = {}
        todo = [start]
        found: ImportEdge | None = None
        while todo and found is None:
            nxt = []
            for v in todo:
                for e in graph.get(v, []):
                    if e.target == start:
                        found = e
                        break
                    if e.target in members and e.target not in prev and e.target != start:
                        prev[e.target] = e
                        nxt.append(e.target)
                if found is not None:
                    break
            todo = nxt
        assert found is not None
        path = [found]
        while path[0].source != start:
            path.insert(0, prev[path[0].source])
        cycles.append(path)
    return cycles
