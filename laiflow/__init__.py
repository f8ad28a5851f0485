"""laiflow: leaf area and Leaf Area Index of corn from 3D point clouds.

>>> import laiflow
>>> result = laiflow.run("scene.ply", plant_height=0.9)   # doctest: +SKIP
>>> result.leaf_area_m2, result.lai                        # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

from laiflow._version import __version__
from laiflow.errors import LaiflowError

__all__ = ["LaiflowError", "__version__", "load_flow", "read", "run"]


def __getattr__(name: str) -> Any:
    # Lazy: `import laiflow` stays cheap (the CLI lists stages without numpy-heavy imports).
    if name == "run":
        from laiflow.api import run

        return run
    if name == "read":
        from laiflow.io import read

        return read
    if name == "load_flow":
        from laiflow.flow.spec import load_flow

        return load_flow
    raise AttributeError(f"module 'laiflow' has no attribute {name!r}")
