"""Write a synthetic scene to disk and find its truth beside a cloud file.

``write_scene(scene, "plot.ply")`` writes three files, each atomically:

* ``plot.ply``: the cloud, through :func:`laiflow.io.write` (no label fields,
  like a real reconstruction);
* ``plot.truth.json``: the truth dict (schema ``laiflow.truth/1``);
* ``plot.truth.npz``: per-point ``cls``, ``leaf_id``, ``plant_id`` arrays,
  row-aligned with the cloud file.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, cast

import numpy as np

from laiflow.errors import InputError
from laiflow.synth.scene import TRUTH_SCHEMA, SynthScene

__all__ = ["load_truth", "truth_paths", "write_scene"]

logger = logging.getLogger(__name__)

LABEL_KEYS = ("cls", "leaf_id", "plant_id")


def truth_paths(cloud_path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(<stem>.truth.json, <stem>.truth.npz)`` beside ``cloud_path``."""
    p = Path(cloud_path)
    stem = p.with_suffix("")
    return stem.with_name(stem.name + ".truth.json"), stem.with_name(stem.name + ".truth.npz")


def write_scene(scene: SynthScene, path: str | os.PathLike[str]) -> tuple[Path, Path, Path]:
    """Write the cloud, its truth and its labels.

    Parameters
    ----------
    scene : SynthScene
    path : str or path-like
        Cloud file; the format follows the extension (see :func:`laiflow.io.write`).

    Returns
    -------
    (Path, Path, Path)
        The cloud, truth JSON and labels NPZ paths.
    """
    from laiflow.io import atomic_write, atomic_write_json, write

    path = Path(path)
    json_path, npz_path = truth_paths(path)
    write(scene.cloud, path, labels=False)
    with atomic_write(npz_path, "wb") as f:
        np.savez_compressed(f, **cast(dict[str, Any], {k: np.asarray(scene.labels[k]) for k in LABEL_KEYS}))
    atomic_write_json(json_path, scene.truth)
    logger.info("wrote synthetic scene %s (+ truth %s, %s)", path, json_path.name, npz_path.name)
    return path, json_path, npz_path


def load_truth(cloud_path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """Truth and per-point labels written by :func:`write_scene` beside ``cloud_path``.

    Returns
    -------
    (truth, labels) or None
        ``None`` when there is no ``<stem>.truth.json`` beside the cloud.

    Raises
    ------
    InputError
        The truth JSON exists but is unreadable, of another schema, or its
        ``.truth.npz`` labels are missing or broken.
    """
    json_path, npz_path = truth_paths(cloud_path)
    if not json_path.is_file():
        return None
    try:
        truth = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{json_path}: cannot read the truth JSON ({exc}); regenerate it with write_scene") from exc
    if not isinstance(truth, dict) or truth.get("schema") != TRUTH_SCHEMA:
        got = truth.get("schema") if isinstance(truth, dict) else type(truth).__name__
        raise InputError(f"{json_path}: truth schema is {got!r}, expected {TRUTH_SCHEMA!r}; regenerate it")
    if not npz_path.is_file():
        raise InputError(f"{npz_path}: labels file missing beside {json_path.name}; regenerate with write_scene")
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            labels = {k: z[k] for k in LABEL_KEYS}
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{npz_path}: cannot read labels cls/leaf_id/plant_id ({exc}); regenerate it") from exc
    n = truth.get("n_points")
    if n is not None and any(len(v) != n for v in labels.values()):
        raise InputError(f"{npz_path}: labels have {len(labels['cls'])} rows but the truth says {n}; regenerate it")
    return truth, labels
