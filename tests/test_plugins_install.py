"""Really uninstalling laiflow-poisson removes its stages with a clear error; reinstalling brings them back.

This mutates the virtual environment, so it is careful:

- every pip and laiflow call runs in a subprocess of this interpreter;
- before uninstalling, it checks that an offline reinstall can work (``setuptools`` able
  to build wheels without downloading: ``wheel`` present or setuptools >= 70.1), and
  skips otherwise: it never removes what it cannot put back;
- the reinstall is in a ``finally``, retried once, and the test starts by reinstalling
  if an earlier run was killed between the two;
- an exclusive file lock keeps two runs of it (two checkouts, two workers) apart.
"""

from __future__ import annotations

import fcntl
import importlib.util
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from laiflow import registry

REPO = Path(__file__).resolve().parents[1]
PLUGIN = REPO / "plugins" / "laiflow-poisson"
DIST = "laiflow-poisson"
LOCK = Path(sys.prefix) / ".laiflow-plugin-install-test.lock"

pytestmark = [pytest.mark.slow, pytest.mark.serial]


def sh(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


def installed() -> bool:
    return sh("-m", "pip", "show", "-q", DIST).returncode == 0


def reinstall() -> subprocess.CompletedProcess[str]:
    return sh("-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index", "-e", str(PLUGIN))


def _least_setuptools() -> tuple[int, int]:
    """The setuptools version the plugin's own ``[build-system] requires`` asks for (0.0: any)."""
    import re
    import tomllib

    requires = tomllib.loads((PLUGIN / "pyproject.toml").read_text())["build-system"]["requires"]
    for r in requires:
        m = re.fullmatch(r"setuptools\s*>=\s*(\d+)(?:\.(\d+))?.*", r.strip())
        if m:
            return int(m.group(1)), int(m.group(2) or 0)
    return 0, 0


def can_build_offline() -> bool:
    """Whether the venv's own setuptools can rebuild the plugin without downloading (no build isolation).

    It must meet the plugin's build requirement (its SPDX licence needs setuptools >= 77), and
    build wheels: ``wheel`` present or setuptools >= 70.1.
    """
    try:
        import setuptools

        major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    except (ImportError, ValueError):
        return False
    if (major, minor) < _least_setuptools():
        return False
    return importlib.util.find_spec("wheel") is not None or (major, minor) >= (70, 1)


@contextmanager
def venv_lock() -> Iterator[None]:
    with open(LOCK, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def restore() -> None:
    """Put laiflow-poisson back; one retry; fail loudly if impossible."""
    for _ in range(2):
        res = reinstall()
        if res.returncode == 0 and installed():
            break
    else:
        pytest.fail(f"could not reinstall {DIST}; run: {sys.executable} -m pip install -e {PLUGIN}\n{res.stderr}")
    registry.refresh()


def test_uninstalling_the_plugin_removes_its_stages_with_the_pip_hint() -> None:
    if not PLUGIN.is_dir():
        pytest.skip("plugins/laiflow-poisson is not in this checkout")
    if not can_build_offline():
        pytest.skip("cannot reinstall offline (needs the 'wheel' package or setuptools >= 70.1), so not uninstalling")
    with venv_lock():
        if not installed():  # an earlier run was killed midway
            restore()
        try:
            res = sh("-m", "pip", "uninstall", "-y", DIST)
            assert res.returncode == 0, res.stderr
            listing = sh("-m", "laiflow", "stages")
            assert listing.returncode == 0, listing.stderr
            names = {line.split()[0] for line in listing.stdout.splitlines() if line.strip()}
            assert "area.som" in names
            assert "area.poisson_mesh" not in names and "area.ball_pivoting" not in names
            check = sh("-m", "laiflow", "validate", "compare-area")
            assert check.returncode == 2, check.stdout + check.stderr
            err = check.stderr
            assert "area.poisson_mesh" in err and "laiflow-poisson" in err
            assert "pip install laiflow-poisson" in err
            assert "pip install -e plugins/laiflow-poisson" in err
            assert "Traceback" not in err
        finally:
            restore()
        listing = sh("-m", "laiflow", "stages")
        assert "area.poisson_mesh" in listing.stdout
        assert sh("-m", "laiflow", "validate", "compare-area").returncode == 0
        assert sh("-c", "import laiflow_poisson.stages").returncode == 0


def test_compare_area_flow_runs_every_estimator_side_by_side() -> None:
    """With the plugin installed, the built-in flow validates and orders the four estimators."""
    if "area.poisson_mesh" not in registry.entries():
        pytest.skip("laiflow-poisson is not installed")
    from laiflow.flow.spec import load_flow

    flow = load_flow("compare-area")
    area = [(s.id, s.type) for s in flow.stages if s.type.startswith("area.")]
    assert area == [
        ("leaf_surface", "area.leaf_surface"),
        ("som", "area.som"),
        ("som_plain", "area.som"),
        ("som_corrected", "area.som"),
        ("flattened", "area.flattened_delaunay"),
        ("allometric", "area.allometric"),
        ("poisson", "area.poisson_mesh"),
    ]
    assert flow.stages[[s.id for s in flow.stages].index("leaf_surface")].stage.params.primary is True
    paper = [s.type for s in load_flow("laiflow").stages]
    assert [s.type for s in flow.stages if not s.type.startswith("area.")] == [
        t for t in paper if not t.startswith("area.")
    ]
