"""The whole tree is as ``ruff format`` writes it and clean under ``ruff check`` (pyproject's [tool.ruff])."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess[str]:
    # ruff ships with the dev extras; without it the check has not run, which is a failure, not a skip.
    if importlib.util.find_spec("ruff") is None:
        pytest.fail(f"ruff is not installed for {sys.executable}: pip install -e .[dev]")
    # --no-cache: parallel test workers would otherwise write .ruff_cache into the checkout at once.
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args, "--no-cache", "."],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_ruff_format_check() -> None:
    out = _ruff("format", "--check")
    assert out.returncode == 0, f"ruff format --check . (fix: ruff format .):\n{out.stdout}{out.stderr}"


def test_ruff_check() -> None:
    out = _ruff("check")
    assert out.returncode == 0, f"ruff check . (many are fixed by ruff check --fix .):\n{out.stdout}{out.stderr}"
