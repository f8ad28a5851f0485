"""docs/method.md's "Ledger of constants" stays in step with the code (issue 26, section 3).

Every module-level numeric constant of ``laiflow/geometry`` (UPPER_CASE names bound to a number,
a tuple of numbers or arithmetic of those and of earlier such constants; found with ``ast``, not
imported) and every numeric default of a built-in stage's ``Params`` (the stages of laiflow's own
``pyproject.toml``, not plugins) has a row with the code's value; every keyword default the ledger
names exists with that value; no row names something that no longer exists.
"""

from __future__ import annotations

import ast
import functools
import importlib
import math
import operator
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GEOMETRY = REPO / "laiflow" / "geometry"
METHOD = REPO / "docs" / "method.md"

MODULE_TABLE = "### Module constants of `laiflow.geometry`"
STAGE_TABLE = "### Stage parameter defaults"
KEYWORD_TABLE = "### Keyword defaults named by issue 26"

_OPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
    ast.LShift: operator.lshift,
    ast.FloorDiv: operator.floordiv,
}


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _eval(node: ast.AST, env: dict[str, object]):
    """Value of a numeric expression (numbers, names in ``env``, + - * / ** << //, tuples); None otherwise."""
    if isinstance(node, ast.Constant):
        return node.value if _number(node.value) else None
    if isinstance(node, ast.Name):
        return env.get(node.id)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _eval(node.operand, env)
        return None if v is None or not _number(v) else (-v if isinstance(node.op, ast.USub) else v)
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        a, b = _eval(node.left, env), _eval(node.right, env)
        return None if not (_number(a) and _number(b)) else _OPS[type(node.op)](a, b)
    if isinstance(node, ast.Tuple) and node.elts:
        vals = [_eval(e, env) for e in node.elts]
        return None if any(not _number(v) for v in vals) else tuple(vals)
    return None


@functools.cache
def code_constants() -> dict[str, object]:
    """``subpackage.module.NAME`` (relative to laiflow.geometry) -> value, by ast."""
    out: dict[str, object] = {}
    for path in sorted(GEOMETRY.rglob("*.py")):
        mod = ".".join(path.relative_to(GEOMETRY).with_suffix("").parts)
        env: dict[str, object] = {}
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                target, value = node.targets[0], node.value
            elif isinstance(node, ast.AnnAssign) and node.value is not None:
                target, value = node.target, node.value
            else:
                continue
            if isinstance(target, ast.Name) and target.id.isupper():
                v = _eval(value, env)
                if v is not None:
                    env[target.id] = v
                    out[f"{mod}.{target.id}"] = v
    return out


def stage_defaults() -> dict[str, object]:
    """``stage.param`` -> default, numeric fields of every built-in stage's Params."""
    eps = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]["entry-points"]
    out: dict[str, object] = {}
    for name, target in sorted(eps["laiflow.stages"].items()):
        mod, cls = target.split(":")
        params = getattr(importlib.import_module(mod), cls).Params
        for field, info in params.model_fields.items():
            v = info.default
            if _number(v) or (isinstance(v, tuple) and v and all(_number(x) for x in v)):
                out[f"{name}.{field}"] = v
    return out


def keyword_default(name: str) -> tuple[bool, object]:
    """(exists, default) of ``subpackage.module.function(param)``, by ast."""
    path_part, _, param = name.partition("(")
    param = param.rstrip(")")
    mod, _, func = path_part.rpartition(".")
    path = GEOMETRY.joinpath(*mod.split(".")).with_suffix(".py")
    if not path.exists():
        return False, None
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.FunctionDef) and node.name == func:
            a = node.args
            pos = a.posonlyargs + a.args
            pairs = list(zip(pos[len(pos) - len(a.defaults) :], a.defaults)) + list(zip(a.kwonlyargs, a.kw_defaults))
            for arg, default in pairs:
                if arg.arg == param and default is not None:
                    return True, _eval(default, {})
    return False, None


def ledger_rows() -> dict[str, dict[str, tuple[str, str, int]]]:
    """table heading -> {name: (value cell, last cell, line number)}."""
    text = METHOD.read_text(encoding="utf-8")
    assert "\n## Ledger of constants\n" in text, "docs/method.md has no '## Ledger of constants' section"
    section = text.split("\n## Ledger of constants\n", 1)[1].split("\n## ", 1)[0]
    first = text[: text.index("\n## Ledger of constants\n")].count("\n") + 3
    tables: dict[str, dict[str, tuple[str, str, int]]] = {}
    current = None
    for k, line in enumerate(section.split("\n")):
        if line.startswith("### "):
            current = line.strip()
            tables.setdefault(current, {})
        elif line.startswith("| `") and current is not None:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            assert len(cells) == 6, f"docs/method.md:{first + k}: a ledger row has 6 cells, this one {len(cells)}"
            name = cells[0].strip("`")
            assert name not in tables[current], f"docs/method.md:{first + k}: {name} twice in {current}"
            tables[current][name] = (cells[1].strip("`"), cells[5], first + k)
    return tables


def _same(a, b) -> bool:
    if isinstance(a, tuple) or isinstance(b, tuple):
        return isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b) and all(map(_same, a, b))
    return _number(a) and _number(b) and math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)


def _check(table: str, rows: dict, code: dict, problems: list[str]) -> None:
    for name, value in code.items():
        if name not in rows:
            problems.append(f"add a row to '{table}': `{name}` = {value!r}")
            continue
        cell, _, line = rows[name]
        got = _eval(ast.parse(cell, mode="eval").body, {}) if cell else None
        if not _same(got, value):
            problems.append(f"docs/method.md:{line}: `{name}` says {cell}, the code has {value!r}: fix the row")
    for name, (_, _, line) in rows.items():
        if name not in code:
            problems.append(f"docs/method.md:{line}: `{name}` no longer exists in the code: remove or rename the row")


def test_ledger_matches_the_code() -> None:
    tables = ledger_rows()
    for heading in (MODULE_TABLE, STAGE_TABLE, KEYWORD_TABLE):
        assert heading in tables, f"docs/method.md's ledger lacks the table '{heading}'"
    problems: list[str] = []
    _check(MODULE_TABLE, tables[MODULE_TABLE], code_constants(), problems)
    _check(STAGE_TABLE, tables[STAGE_TABLE], stage_defaults(), problems)
    keywords = {}
    for name in tables[KEYWORD_TABLE]:
        exists, value = keyword_default(name)
        if exists:
            keywords[name] = value
    _check(KEYWORD_TABLE, tables[KEYWORD_TABLE], keywords, problems)
    assert not problems, "the ledger of constants (docs/method.md) is out of step:\n" + "\n".join(problems)


def test_ledger_parser_sees_every_kind() -> None:
    # the scan must find what the ledger is about, or the test above could pass on nothing
    consts = code_constants()
    assert _number(consts["leaf.margins.WIDE_WINDOWS"])
    assert consts["filters.clusters.SLAB_POINTS"] == 1 << 18
    assert consts["_core.delaunay2d._CCW_BOUND"] > 0
    assert stage_defaults()["segment.skf.sigma"] == 0.1
    assert keyword_default("segment.fragments.merge_fragments(max_gap)") == (True, 4.0)
    assert keyword_default("segment.fragments.merge_fragments(no_such)") == (False, None)


def test_every_row_has_a_reason_and_an_origin() -> None:
    text = METHOD.read_text(encoding="utf-8").split("\n")
    for rows in ledger_rows().values():
        for name, (_, _, line) in rows.items():
            cells = [c.strip() for c in text[line - 1].strip().strip("|").split("|")]
            assert all(cells[2:5]), f"docs/method.md:{line}: `{name}` needs its unit, why and chosen-on cells"
            assert cells[5], f"docs/method.md:{line}: `{name}`: write 'not measured' when not measured"
