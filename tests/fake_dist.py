"""A fake installed distribution for the tests: a module and a ``.dist-info`` advertising its stages.

Put its folder first on ``sys.path`` (``monkeypatch.syspath_prepend``) or on ``PYTHONPATH``
(for a subprocess), and ``laiflow.stages`` entry points find the stages as those of an
installed plugin.
"""

from __future__ import annotations

import textwrap
from pathlib import Path


def make_dist(root: Path, dist: str, module: str, source: str, entries: dict[str, str]) -> Path:
    """Write ``root/<module>.py`` and a .dist-info of ``dist`` advertising ``entries`` in laiflow.stages.

    ``entries`` maps stage names to ``module:Class``. Returns ``root``.
    """
    root.mkdir(parents=True, exist_ok=True)
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{dist.replace('-', '_')}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    lines = "\n".join(f"{k} = {v}" for k, v in entries.items())
    (info / "entry_points.txt").write_text(f"[laiflow.stages]\n{lines}\n")
    return root
