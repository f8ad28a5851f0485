"""The result of a run: numbers, the labelled cloud and provenance; and writing it out.

``result.json`` follows the schema documented in ``docs/result-schema.md``
(``"schema": "laiflow.result/1"``).
"""

from __future__ import annotations

import csv
import io as _io
import os
import platform
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from laiflow._version import __version__
from laiflow.cloud import Cloud, PointClass
from laiflow.errors import InputError
from laiflow.flow.data import FlowData

SCHEMA = "laiflow.result/1"

__all__ = ["SCHEMA", "Result", "build_result"]


def _f(x: Any, nd: int = 6) -> float | None:
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if np.isfinite(x) else None


def _pair(v: Any, nd: int = 6) -> list[float | None] | None:
    return None if v is None else [_f(v[0], nd), _f(v[1], nd)]


def _vec(v: Any, nd: int = 6) -> list[float] | None:
    return None if v is None else [round(float(a), nd) for a in np.asarray(v).ravel()]


@dataclass
class Result:
    """Everything a run produced. ``data`` is the JSON content of result.json."""

    data: dict[str, Any]
    cloud: Cloud
    flow_data: FlowData | None = field(default=None, repr=False)

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    @property
    def leaf_area_m2(self) -> float | None:
        return self.data.get("leaf_area_m2")

    @property
    def lai(self) -> float | None:
        """The paper's ratio A_GL / A_PGL (Eq. 1); the old name of :attr:`paper_lai_ratio`."""
        return self.data.get("lai")

    @property
    def paper_lai_ratio(self) -> float | None:
        """The paper's ratio A_GL / A_PGL (Eq. 1): leaf area over the area of its own top-view shadow."""
        return self.data.get("paper_lai_ratio")

    @property
    def lai_ground(self) -> float | None:
        """Leaf area per unit ground area of the plot (``ground_area_source`` says where the area came from)."""
        return self.data.get("lai_ground")

    @property
    def leaves(self) -> list[dict[str, Any]]:
        return list(self.data.get("leaves", []))

    @property
    def plants(self) -> list[dict[str, Any]]:
        return list(self.data.get("plants", []))

    @property
    def warnings(self) -> list[dict[str, str]]:
        return list(self.data.get("warnings", []))

    def table(self) -> str:
        """A short human-readable summary table."""
        d = self.data
        lines = [f"{'plant':>5} {'leaves':>6} {'height_m':>9} {'leaf_area_m2':>13}"]
        for p in d.get("plants", []):
            lines.append(
                f"{p['id']:>5} {p['n_leaves']:>6} {_fmt(p.get('height_m'), 9, 3)} {_fmt(p.get('leaf_area_m2'), 13, 4)}"
            )
        lines.append("")
        interval = d.get("leaf_area_interval_m2")
        within = (
            f"; {100 * d['interval_level']:.0f} % interval {interval[0]:.4f}-{interval[1]:.4f}"
            if interval and d.get("interval_level") and None not in interval
            else ""
        )
        lines.append(
            f"leaf area A_GL        {_fmt(d.get('leaf_area_m2'), 10, 4)} m2 ({len(d.get('leaves', []))} leaves{within})"
        )
        lines.append(f"projected area A_PGL  {_fmt(d.get('projected_leaf_area_m2'), 10, 4)} m2")
        lines.append(f"paper's A_GL / A_PGL  {_fmt(d.get('paper_lai_ratio'), 10, 3)}  (Eq. 1; not per ground area)")
        if d.get("lai_ground") is not None:
            lines.append(
                f"LAI per ground area   {_fmt(d.get('lai_ground'), 10, 3)}  "
                f"(on {d.get('ground_area_m2'):.4g} m2, from {d.get('ground_area_source')})"
            )
        r = d.get("rows") or {}
        if r.get("n_rows"):
            per_row = ", ".join(str(x["n_plants"]) for x in r["rows"])
            lines.append(f"rows                  {r['n_rows']:>10} (plants per row {per_row})")
        lines.append(f"scale                 {_fmt(d.get('scale_m_per_unit'), 10, 6)} m/unit ({d.get('scale_source')})")
        n_warn = len(d.get("warnings", []))
        if n_warn:
            # the warnings themselves were logged (stderr) as they happened: counted here, not printed twice
            lines.append(f"{n_warn} warning{'s' if n_warn > 1 else ''} (logged as they arose; listed in result.json)")
        return "\n".join(lines)

    def write(self, out_dir: str | Path) -> Path:
        """Write result.json, leaves.csv, plants.csv and segmented.ply into ``out_dir``.

        All files are first written to a temporary folder beside ``out_dir`` and then
        moved in, result.json last: a failure leaves any previous result untouched and
        never a result.json that looks finished.
        """
        from laiflow.io import write_segmented_ply
        from laiflow.io.atomic import atomic_write_json

        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=".laiflow-tmp-", dir=out))
        except OSError as exc:
            raise InputError(f"cannot write to {out}: {exc.strerror or exc}; choose another --out folder") from None
        names = ("segmented.ply", "leaves.csv", "plants.csv", "result.json")  # result.json last
        try:
            write_segmented_ply(self.cloud, tmp / "segmented.ply")
            (tmp / "leaves.csv").write_text(_csv(self.data.get("leaves", []), LEAF_COLUMNS), encoding="utf-8")
            (tmp / "plants.csv").write_text(_csv(self.data.get("plants", []), PLANT_COLUMNS), encoding="utf-8")
            atomic_write_json(tmp / "result.json", self.data)
            _swap_in(tmp, out, names)
        except OSError as exc:
            raise InputError(
                f"cannot write the results to {out}: {exc.strerror or exc}; nothing was overwritten"
            ) from None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return out


def _swap_in(tmp: Path, out: Path, names: tuple[str, ...]) -> None:
    """Move ``names`` from ``tmp`` into ``out`` as one unit.

    The previous files are first moved aside (result.json first, so the folder never
    holds a finished-looking result.json beside new files); if any move fails the new
    files are removed and the previous ones put back before the error propagates.
    """
    backup = tmp / ".previous"
    backup.mkdir()
    aside: list[str] = []
    placed: list[str] = []
    try:
        for name in (names[-1], *names[:-1]):
            if (out / name).exists():
                os.replace(out / name, backup / name)
                aside.append(name)
        for name in names:
            os.replace(tmp / name, out / name)
            placed.append(name)
    except OSError:
        for name in placed:
            (out / name).unlink(missing_ok=True)
        for name in reversed(aside):
            try:
                os.replace(backup / name, out / name)
            except OSError:  # the rename back failed too: that previous file is lost, never mixed
                pass
        raise


def _fmt(x: Any, w: int, nd: int) -> str:
    return f"{x:>{w}.{nd}f}" if isinstance(x, (int, float)) else f"{'-':>{w}}"


LEAF_COLUMNS = [
    "id",
    "plant_id",
    "area_m2",
    "area_lo_m2",
    "area_hi_m2",
    "length_m",
    "max_width_m",
    "inclination_deg",
    "n_points",
    "flags",
]
PLANT_COLUMNS = [
    "id",
    "base_x",
    "base_y",
    "base_z",
    "height_m",
    "leaf_area_m2",
    "leaf_area_lo_m2",
    "leaf_area_hi_m2",
    "n_leaves",
]


def _csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        row = dict(r)
        if "base" in row and row["base"] is not None:
            row["base_x"], row["base_y"], row["base_z"] = row["base"]
        if isinstance(row.get("flags"), list):
            row["flags"] = ";".join(row["flags"])
        w.writerow(["" if row.get(c) is None else row.get(c) for c in columns])
    return buf.getvalue()


def _options(options: Any) -> dict[str, Any] | None:
    """The run options that shaped the numbers (scale inputs, up, planting geometry, seed)."""
    if options is None:
        return None
    from dataclasses import asdict

    d = asdict(options)
    d.pop("progress", None)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def build_result(
    data: FlowData,
    *,
    warnings: list[dict[str, str]],
    timings: dict[str, float],
    provenance: dict[str, Any],
    input_info: dict[str, Any],
    options: Any = None,
    passes: dict[str, Any] | None = None,
) -> Result:
    """Assemble result.json content from the final flow data.

    ``passes`` says how often the flow ran (``{"n": 2, "reason": "pot", ...}`` when
    :func:`laiflow.run` ran it again for a potted plant); default one pass.
    """
    cloud = data.cloud
    s = data.scale_m_per_unit
    off = cloud.offset
    ground = None
    if data.ground is not None:
        n = np.asarray(data.ground.normal, float)
        ground = {
            "normal": _vec(n),
            "offset": _f(data.ground.offset - float(n @ off), 9),
            "found": bool(data.ground.found),
            "frame": "input coordinates: normal . x + offset = 0, normal towards the plants",
        }
    plants = []
    for p in sorted(data.plants.values(), key=lambda p: p.id):
        base_in = None if p.base_m is None else np.asarray(p.base_m) / s + off
        plants.append(
            {
                "id": int(p.id),
                "base": _vec(base_in),
                "height_m": _f(p.height_m),
                "leaf_area_m2": _f(p.leaf_area_m2),
                "leaf_area_lo_m2": _f(p.leaf_area_lo_m2),
                "leaf_area_hi_m2": _f(p.leaf_area_hi_m2),
                "n_leaves": int(p.n_leaves),
            }
        )
    leaves = []
    for lf in sorted(data.leaves.values(), key=lambda l: l.id):
        leaves.append(
            {
                "id": int(lf.id),
                "plant_id": int(lf.plant_id),
                "area_m2": _f(lf.area_m2, 7),
                "area_lo_m2": _f(lf.area_lo_m2, 7),
                "area_hi_m2": _f(lf.area_hi_m2, 7),
                "length_m": _f(lf.length_m),
                "max_width_m": _f(lf.max_width_m),
                "inclination_deg": _f(lf.inclination_deg, 2),
                "n_points": int(lf.n_points),
                "flags": list(lf.flags),
            }
        )
    counts = {c.name.lower(): int((cloud.cls == c.value).sum()) for c in PointClass}
    m = data.metrics
    content = {
        "schema": SCHEMA,
        "input": input_info,
        "leaf_area_m2": _f(m.get("leaf_area_m2"), 7),
        "leaf_area_interval_m2": _pair(m.get("leaf_area_interval_m2"), 7),
        "interval_level": m.get("interval_level"),
        "projected_leaf_area_m2": _f(m.get("projected_leaf_area_m2"), 7),
        "paper_lai_ratio": _f(m.get("paper_lai_ratio", m.get("lai")), 5),
        "lai": _f(m.get("lai"), 5),
        "lai_interval": _pair(m.get("lai_interval"), 5),
        "lai_ground_interval": _pair(m.get("lai_ground_interval"), 5),
        "lai_ground": _f(m.get("lai_ground"), 5),
        "ground_area_m2": _f(m.get("ground_area_m2"), 6),
        "ground_area_source": m.get("ground_area_source"),
        "implied_plants": _f(m.get("implied_plants"), 3),
        "rows": m.get("rows"),
        "scale_m_per_unit": _f(s, 9),
        "scale_source": data.scale_source,
        "point_spacing_m": _f(data.spacing_m if data.spacing is not None else None, 7),
        "ground_plane": ground,
        "up": m.get("up"),
        "n_plants": len(plants),
        "n_leaves": len(leaves),
        "plants": plants,
        "leaves": leaves,
        "estimators": data.estimators,
        "primary_estimator": data.primary_area,
        "point_classes": counts,
        "passes": dict(passes) if passes is not None else {"n": 1, "reason": None},
        "warnings": list(warnings),
        "timings_s": timings,
        "provenance": {
            "laiflow_version": __version__,
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "flow": provenance,
            "options": _options(options),
        },
    }
    return Result(content, cloud, data)
