"""laiflow: leaf area and Leaf Area Index of corn from 3D point clouds."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("laiflow")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

from laiflow.errors import LaiflowError

__all__ = ["__version__", "LaiflowError"]
