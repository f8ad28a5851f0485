"""The installed laiflow's version, in a module of its own.

Modules read it from here, not from the package (whose ``laiflow.run`` and ``laiflow.read``
import the API lazily): ``from laiflow import __version__`` in :mod:`laiflow.result` made the
package and the API import each other.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("laiflow")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
