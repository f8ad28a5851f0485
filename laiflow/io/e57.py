"""E57 reading through the optional ``pye57`` package (``pip install 'laiflow[e57]'``)."""

from __future__ import annotations

import logging
import os

import numpy as np

from laiflow.cloud import Cloud
from laiflow.io._common import check_file, colours_to_unit, describe, fail, make_cloud

__all__ = ["read_e57"]

logger = logging.getLogger(__name__)


def read_e57(path: str | os.PathLike[str]) -> Cloud:
    """Read every scan of an E57 file, in the file's common frame, as one cloud.

    Colours (``colorRed/Green/Blue``) and ``intensity`` are kept when present.
    """
    check_file(path)
    try:
        import pye57
    except ImportError:
        raise fail(path, "reading E57 needs the optional extra: pip install 'laiflow[e57]'") from None
    try:
        e57 = pye57.E57(os.fspath(path))
        scans = [
            e57.read_scan(i, intensity=True, colors=True, transform=True, ignore_missing_fields=True)
            for i in range(e57.scan_count)
        ]
    except Exception as exc:  # pye57 raises its own and libE57 errors
        raise fail(path, f"not a readable E57 file ({describe(exc)})") from exc
    if not scans:
        raise fail(path, "E57 file holds no scans")

    def cat(key: str) -> np.ndarray | None:
        parts = [s.get(key) for s in scans]
        if any(p is None or len(p) == 0 for p in parts):
            return None
        return np.concatenate([np.asarray(p) for p in parts])

    xyz = [cat(k) for k in ("cartesianX", "cartesianY", "cartesianZ")]
    if any(c is None for c in xyz):
        raise fail(path, "E57 scans have no cartesian coordinates (spherical-only files are not supported)")
    points = np.column_stack(xyz)  # type: ignore[arg-type]
    notes = [f"E57 holds {len(scans)} scans: merged"] if len(scans) > 1 else []
    rgb = [cat(k) for k in ("colorRed", "colorGreen", "colorBlue")]
    colors = None
    if all(c is not None for c in rgb):
        colors = colours_to_unit(np.column_stack(rgb), name="e57", notes=notes)  # type: ignore[arg-type]
    fields = {}
    intensity = cat("intensity")
    if intensity is not None:
        fields["intensity"] = intensity
    return make_cloud(points, colors=colors, fields=fields, path=path, fmt="e57", notes=notes)
