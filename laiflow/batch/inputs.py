"""What a batch runs on: files, folders and globs, per-input scale from a CSV, output names.

Every problem with the inputs is found before anything runs and reported in one line.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from laiflow.errors import InputError, UsageError

__all__ = ["BatchInput", "cloud_suffixes", "expand_inputs", "output_names", "plan_inputs", "read_heights_csv"]

logger = logging.getLogger(__name__)

#: Columns of a ``--heights`` CSV besides ``input``: name -> what it sets.
VALUE_COLUMNS = {"plant_height_m": "plant_height", "scale_m_per_unit": "scale"}
_SHOWN = 5


@dataclass(frozen=True)
class BatchInput:
    """One input of a batch.

    ``given`` is the path as given or as expanded from a folder or glob, ``path`` the
    absolute path workers open, ``name`` the output folder name (``DIR/<name>/``).
    """

    given: str
    path: Path
    name: str
    plant_height: float | None = None
    scale: float | None = None


def _listing(items: Sequence[str], n: int = _SHOWN) -> str:
    shown = ", ".join(items[:n])
    return shown + (f" and {len(items) - n} more" if len(items) > n else "")


def cloud_suffixes() -> tuple[str, ...]:
    """File extensions laiflow reads (``.ply``, ``.laz``, ...), lower case."""
    from laiflow.io import READ_FORMATS

    return tuple(f".{k}" for k in READ_FORMATS)


def _is_glob(text: str) -> bool:
    return any(c in text for c in "*?[")


def expand_inputs(
    items: Sequence[str | os.PathLike[str]], *, recursive: bool = False, exclude: str | os.PathLike[str] | None = None
) -> list[tuple[str, Path]]:
    """Expand files, folders and globs into (as given, absolute path) pairs.

    A file is taken as it is (a wrong format fails that input when it runs); a folder
    gives every point-cloud file inside it (also in sub-folders with ``recursive``);
    a glob (``*``, ``?``, ``[...]``; ``**`` with ``recursive``) gives the point-cloud
    files it matches. Duplicates are dropped, the first occurrence kept. Files that
    folders and globs find below `exclude` (the batch's output folder, whose
    segmented.ply files are point clouds too) are left out, and so are the
    ``*.truth.npz`` label files that ``laiflow synth`` writes beside its clouds.

    Raises
    ------
    InputError
        Listing every item that is missing, an empty folder or a glob matching nothing.
    """
    suffixes = cloud_suffixes()
    skip = None if exclude is None else Path(exclude).resolve()

    def wanted(h: Path) -> bool:
        if not (h.is_file() and h.suffix.lower() in suffixes):
            return False
        if h.name.lower().endswith(".truth.npz"):  # laiflow synth's per-point truth labels, not a cloud
            return False
        return skip is None or not h.resolve().is_relative_to(skip)

    found: list[tuple[str, Path]] = []
    problems: list[str] = []
    for item in items:
        text = os.fspath(item)
        if _is_glob(text) and not Path(text).exists():
            hits = [Path(h) for h in sorted(glob.glob(text, recursive=recursive))]
            hits = [h for h in hits if wanted(h)]
            if not hits:
                problems.append(f"glob {text!r} matches no point-cloud file")
            found.extend((str(h), h) for h in hits)
        elif Path(text).is_dir():
            root = Path(text)
            walk = root.rglob("*") if recursive else root.iterdir()
            hits = sorted(h for h in walk if wanted(h))
            if not hits:
                deep = "" if recursive else " (add --recursive for sub-folders)"
                problems.append(f"folder {text!r} holds no point-cloud file{deep}")
            found.extend((str(h), h) for h in hits)
        elif Path(text).is_file():
            found.append((text, Path(text)))
        else:
            problems.append(f"{text!r} does not exist")
    if problems:
        raise InputError(
            f"{len(problems)} input problem(s): {'; '.join(problems[:_SHOWN])}"
            + ("; ..." if len(problems) > _SHOWN else "")
            + "; fix the paths and rerun"
        )
    if not found:
        raise UsageError("no inputs given; pass point-cloud files, folders or globs")
    out: list[tuple[str, Path]] = []
    seen: set[Path] = set()
    for given, path in found:
        absolute = path.resolve()
        if absolute not in seen:
            seen.add(absolute)
            out.append((given, absolute))
    return out


def _positive(text: str, where: str, column: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{where}: {column} {text!r} is not a positive number; fix that row")
    return v


def read_heights_csv(path: str | os.PathLike[str]) -> dict[str, tuple[str, float]]:
    """Read a ``--heights`` CSV: ``input`` plus ``plant_height_m`` or ``scale_m_per_unit``.

    Returns
    -------
    dict
        ``input`` key (as written) -> (``"plant_height"`` or ``"scale"``, value in m or
        m per unit). With both value columns, each row fills exactly one.

    Raises
    ------
    InputError
        Unreadable file, missing columns, a bad or duplicated row (with its line number).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(
            f"--heights {p}: cannot read it ({getattr(exc, 'strerror', None) or exc}); give a UTF-8 CSV file"
        ) from None
    reader = csv.reader(text.splitlines())
    header = [h.strip().lower() for h in next(reader, [])]
    values = [c for c in VALUE_COLUMNS if c in header]
    if "input" not in header or not values:
        raise InputError(
            f"--heights {p}: needs a header with columns input and plant_height_m "
            f"(or scale_m_per_unit), got {','.join(header) or 'nothing'}"
        )
    col = {name: header.index(name) for name in ["input", *values]}
    table: dict[str, tuple[str, float]] = {}
    for line, row in enumerate(reader, start=2):
        if not any(c.strip() for c in row):
            continue
        where = f"--heights {p} line {line}"
        cell = {k: (row[i].strip() if i < len(row) else "") for k, i in col.items()}
        key = cell["input"]
        filled = [c for c in values if cell[c]]
        if not key or len(filled) != 1:
            raise InputError(f"{where}: needs an input and exactly one of {' or '.join(values)}; fix that row")
        if key in table:
            raise InputError(f"{where}: input {key!r} is listed twice; keep one row per input")
        table[key] = (VALUE_COLUMNS[filled[0]], _positive(cell[filled[0]], where, filled[0]))
    if not table:
        raise InputError(f"--heights {p}: no rows; add one row per input")
    return table


class _KeyIndex:
    """CSV keys by normalised text, by the file they name, and by bare file name."""

    def __init__(self, table: dict[str, tuple[str, float]], base: Path) -> None:
        self.by_text: dict[str, list[str]] = {}
        self.by_file: dict[Path, list[str]] = {}
        self.by_name: dict[str, list[str]] = {}
        for k in table:
            self.by_text.setdefault(os.path.normpath(k), []).append(k)
            for f in {(base / k).resolve(), Path(k).resolve()}:
                self.by_file.setdefault(f, []).append(k)
            if Path(k).name == k:
                self.by_name.setdefault(k, []).append(k)

    def match(self, given: str, path: Path) -> list[str]:
        """Keys naming this input: the path as given, else the same file, else its file name."""
        return self.by_text.get(os.path.normpath(given)) or self.by_file.get(path) or self.by_name.get(path.name) or []


def output_names(paths: Sequence[Path]) -> list[str]:
    """Output folder names: the file stem, plus a short path hash where stems collide.

    The hash depends on the file's absolute path only, so a file keeps its folder
    when the batch is rerun (resuming finds its result).
    """
    stems = [p.stem for p in paths]
    folded = [s.casefold() for s in stems]
    names = []
    for p, s, f in zip(paths, stems, folded):
        if folded.count(f) > 1:
            s = f"{s}-{hashlib.sha1(str(p).encode()).hexdigest()[:8]}"
        names.append(s)
    return names


def plan_inputs(
    items: Sequence[str | os.PathLike[str]],
    *,
    recursive: bool = False,
    plant_height: float | None = None,
    scale: float | None = None,
    heights_csv: str | os.PathLike[str] | None = None,
    exclude: str | os.PathLike[str] | None = None,
) -> list[BatchInput]:
    """Expand the inputs (:func:`expand_inputs`) and give each its scale and output name.

    Raises
    ------
    UsageError
        Contradicting scale options.
    InputError
        Bad inputs, a bad heights CSV, or inputs the CSV does not list (all listed).
    """
    given = sum(x is not None for x in (plant_height, scale, heights_csv))
    if given > 1:
        raise UsageError("give one of --plant-height, --scale or --heights, not several (the scale would be set twice)")
    pairs = expand_inputs(items, recursive=recursive, exclude=exclude)
    names = output_names([p for _, p in pairs])
    if heights_csv is None:
        return [BatchInput(g, p, n, plant_height, scale) for (g, p), n in zip(pairs, names)]
    table = read_heights_csv(heights_csv)
    index = _KeyIndex(table, Path(heights_csv).resolve().parent)
    out, missing, ambiguous = [], [], []
    for (g, p), n in zip(pairs, names):
        keys = index.match(g, p)
        if not keys:
            missing.append(g)
            continue
        if len(keys) > 1:
            ambiguous.append(f"{g} ({', '.join(keys)})")
            continue
        kind, value = table[keys[0]]
        out.append(BatchInput(g, p, n, value if kind == "plant_height" else None, value if kind == "scale" else None))
    if missing:
        raise InputError(
            f"--heights {heights_csv}: no row for {len(missing)} input(s): {_listing(missing)}; "
            "add a row for each (input as given or its file name)"
        )
    if ambiguous:
        raise InputError(
            f"--heights {heights_csv}: several rows match {_listing(ambiguous)}; "
            "use the path as given instead of the file name"
        )
    return out
