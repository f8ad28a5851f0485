"""The project's own files agree with each other."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def _names(reqs):
    out = set()
    for r in reqs:
        name = re.split(r"[<>=!\[ ;]", r, maxsplit=1)[0].strip().lower()
        out.add(name)
    return out


def test_environment_yml_lists_the_pyproject_dependencies():
    py = tomllib.loads((REPO / "pyproject.toml").read_text())
    wanted = _names(py["project"]["dependencies"]) | _names(py["project"]["optional-dependencies"]["dev"])
    # conda spells a few packages differently or splits extras.
    alias = {"dask": {"dask", "distributed"}, "laspy": {"laspy", "lazrs-python"}}
    env = yaml.safe_load((REPO / "environment.yml").read_text())
    have = set()
    for dep in env["dependencies"]:
        if isinstance(dep, dict):
            have |= _names(dep.get("pip", []))
        else:
            have |= _names([dep])
    for name in wanted:
        for n in alias.get(name, {name}):
            assert n in have, f"{n} is in pyproject.toml but not in environment.yml"


def test_builtin_stage_entry_points_resolve():
    py = tomllib.loads((REPO / "pyproject.toml").read_text())
    eps = py["project"]["entry-points"]["laiflow.stages"]
    from laiflow import registry

    for name in eps:
        assert registry.get_stage(name).name == name


def test_readme_opens_with_the_two_commands():
    text = (REPO / "README.md").read_text()
    block = text.split("```bash", 1)[1].split("```", 1)[0]
    cmds = [l.split("#")[0].strip() for l in block.strip().splitlines()]
    assert cmds == ["make demo", "make test"]
    assert "make test" in (REPO / ".ci" / "run").read_text()
