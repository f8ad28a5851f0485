"""Shared test fixtures."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def benchmark_module() -> Callable[[str], ModuleType]:
    """Import a script of ``benchmarks/`` (not a package) by name, leaving ``sys.path`` as it was."""
    import importlib
    import sys

    def load(name: str) -> ModuleType:
        sys.path.insert(0, str(REPO / "benchmarks"))
        try:
            return importlib.import_module(name)
        finally:
            sys.path.remove(str(REPO / "benchmarks"))

    return load


@pytest.fixture
def shared_data() -> Path:
    """../shared/data, or skip when it is absent (it is GPL data never copied into the repo)."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


def _checkout_entry_points() -> None:
    """Make the registry see this checkout's entry points when the installed metadata is older.

    laiflow is installed editable, but its entry points are read from the .dist-info written at
    install time: a stage added to ``pyproject.toml`` since then is unknown until a reinstall. When
    the checkout's ``[project.entry-points."laiflow.stages"]`` differ from the installed ones, a
    copy of the installed .dist-info with this checkout's entry points goes first on ``sys.path``
    (and ``PYTHONPATH``, for the CLI subprocesses), so the tests run what this checkout declares.
    """
    import atexit
    import shutil
    import sys
    import tempfile
    import tomllib
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        dist = distribution("laiflow")
    except PackageNotFoundError:
        return
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    declared = project.get("entry-points", {})
    installed = {g: {e.name: e.value for e in dist.entry_points if e.group == g} for g in declared}
    if all(installed[g] == dict(declared[g]) for g in declared):
        return
    info = Path(str(dist._path))  # type: ignore[attr-defined]  # the .dist-info directory
    root = Path(tempfile.mkdtemp(prefix="laiflow-checkout-eps-"))
    atexit.register(shutil.rmtree, root, True)
    copy = root / info.name
    shutil.copytree(info, copy)
    groups = {"console_scripts": project.get("scripts", {}), **declared}
    text = "".join(f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) + "\n" for g, eps in groups.items())
    (copy / "entry_points.txt").write_text(text, encoding="utf-8")
    sys.path.insert(0, str(root))
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH", "")) if p)
    from laiflow import registry

    registry.refresh()


_checkout_entry_points()
