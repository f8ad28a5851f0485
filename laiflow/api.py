"""The Python API: ``laiflow.run`` for notebooks and scripts."""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from laiflow.cloud import Cloud
from laiflow.errors import UsageError
from laiflow.flow.context import RunOptions
from laiflow.flow.runner import run_flow
from laiflow.flow.spec import Flow, load_flow
from laiflow.result import Result, build_result

__all__ = ["file_sha256", "parse_up", "run"]

log = logging.getLogger("laiflow")

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def parse_up(up: str | tuple[float, float, float] | None) -> tuple[float, float, float] | None:
    """``'z'``, ``'-y'``, ... or a 3-vector to a unit vector; None stays None."""
    if up is None:
        return None
    if isinstance(up, str):
        key = up.strip().lower()
        sign = -1.0 if key.startswith("-") else 1.0
        axis = _AXES.get(key.lstrip("+-"))
        if axis is None:
            raise UsageError(f"--up {up!r}: expected one of x, y, z, -x, -y, -z")
        return (sign * axis[0], sign * axis[1], sign * axis[2])
    v = np.asarray(up, dtype=float).reshape(3)
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm == 0:
        raise UsageError(f"up vector {up!r} must be a non-zero 3-vector")
    return (float(v[0] / norm), float(v[1] / norm), float(v[2] / norm))


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _overrides_from_kwargs(kwargs: dict[str, Any]) -> list[str]:
    out = []
    for key, value in kwargs.items():
        # Python identifiers cannot hold dots: area__som__rows or "area.som.rows".
        out.append(f"{key.replace('__', '.')}={value}")
    return out


def _with_labels(flow: Any, flow_obj: Flow, labels: str, overrides: list[str]) -> Flow:
    """``flow_obj`` loaded again with ``segment.given_labels.column`` set to ``labels``."""
    if not any(s.type == "segment.given_labels" for s in flow_obj.stages):
        raise UsageError(
            f"--labels {labels}: the flow {flow_obj.name!r} finds the leaves itself and reads no label column; "
            "use --flow measure (or a flow with the stage segment.given_labels)"
        )
    if isinstance(flow, Flow):
        raise UsageError("labels= needs the flow by name, path or mapping, not a loaded Flow (set its column instead)")
    # JSON text is a YAML string: a column named 1 or true stays a name
    return load_flow(flow, overrides=[*overrides, f"segment.given_labels.column={json.dumps(labels)}"])


def run(
    cloud_or_path: Cloud | str | Path | np.ndarray,
    flow: str | Path | dict[str, Any] | Flow = "laiflow",
    *,
    plant_height: float | None = None,
    scale: float | None = None,
    up: str | tuple[float, float, float] | None = None,
    row_spacing: float | None = None,
    plant_spacing: float | None = None,
    ground_area: float | None = None,
    seed: int = 0,
    overrides: list[str] | None = None,
    format: str | None = None,
    progress: bool | None = None,
    mesh_points: int | None = None,
    mesh_spacing: float | None = None,
    labels: str | None = None,
    **param_overrides: Any,
) -> Result:
    """Run a flow on a cloud and return its :class:`~laiflow.result.Result`.

    Parameters
    ----------
    cloud_or_path : Cloud, path or (N, 3) ndarray
        The point cloud (any supported file format, or an array in input units). A Cloud is
        not changed: the result's ``cloud`` is a new one with the labels, sharing its coordinates.
    flow : str, path, dict or Flow
        A built-in flow name (default ``"laiflow"``), a YAML path, a parsed mapping or a
        loaded flow.
    plant_height : float, optional
        Real height in metres of the tallest plant above the soil (Eq. 8 scaling).
    scale : float, optional
        Metres per input unit, when known. Exclusive with ``plant_height``. With
        neither, the input is taken to be in metres.
    up : {'x','y','z','-x','-y','-z'} or 3-vector, optional
        The up direction in input axes, for clouds without ground or upside down.
    row_spacing, plant_spacing : float, optional
        Planting geometry in metres, for the agronomic LAI (leaf area per ground area).
    ground_area : float, optional
        Ground area in m2 the plants occupy, instead of the planting geometry.
    overrides : list of str, optional
        ``stage.param=value`` items, as ``--set`` on the command line.
    mesh_points, mesh_spacing : int or float, optional
        For a mesh file (OBJ, glTF/GLB, PLY with faces): sample exactly this many points,
        or one per square of side ``mesh_spacing`` (input units) of surface, instead of one
        per square of the mesh's median edge length (``seed`` seeds the draw; see
        :mod:`laiflow.io.mesh`).
    labels : str, optional
        The integer column holding each point's leaf id (``--labels``), for a flow that takes
        its leaves from the input (``segment.given_labels``, e.g. ``flow="measure"``).
    **param_overrides
        Also overrides, with ``__`` for dots: ``run(path, area__som__rows=24)``.

    Notes
    -----
    A potted plant is run twice. When ``plants.stems`` finds leaf-like pieces below the
    lowest stem foot (the pot's wall and bottom) and that foot stands well above the
    base plane (the pot's bottom, or the lowest points where no soil plane was found), the
    flow runs again with the soil plane through the foot, so that the pot is not plant and
    the plant height of Eq. 8 is measured from the pot's rim (``FlowData.pot`` of the first
    pass is the plane, given to the flow's ground stage as ``RunOptions.soil_plane``). So it
    does when a soil plane was found but no leaf or stem point comes within 10 spacings (and
    4 cm) of it and the foot stands as high: a pot on a table whose wall the scan missed. The
    result carries the warning ``pot`` and the first pass's seconds as
    ``metrics["pot_first_pass_s"]``. A flow without a stage that provides ``ground`` runs once.
    """
    if plant_height is not None and scale is not None:
        raise UsageError("give either --plant-height or --scale, not both (the scale would be set twice)")
    for label, v in (
        ("plant height", plant_height),
        ("scale", scale),
        ("row spacing", row_spacing),
        ("plant spacing", plant_spacing),
        ("ground area", ground_area),
    ):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise UsageError(f"{label} must be a positive number, got {v!r}")
    if (row_spacing is None) != (plant_spacing is None):
        raise UsageError("give both --row-spacing and --plant-spacing (or --ground-area) for the agronomic LAI")
    all_overrides = list(overrides or []) + _overrides_from_kwargs(param_overrides)
    flow_obj = flow if isinstance(flow, Flow) else load_flow(flow, overrides=all_overrides)
    if labels is not None:
        flow_obj = _with_labels(flow, flow_obj, labels, all_overrides)

    input_info: dict[str, Any]
    if isinstance(cloud_or_path, Cloud):
        # a Cloud of its own (the caller's coordinates and fields, shared, not copied; fresh labels),
        # so that the caller's Cloud and earlier results keep their labels
        cloud = replace(cloud_or_path, fields=dict(cloud_or_path.fields), meta=dict(cloud_or_path.meta))
        input_info = {
            "path": cloud.source,
            "sha256": file_sha256(cloud.source) if cloud.source and Path(cloud.source).is_file() else None,
        }
    elif isinstance(cloud_or_path, np.ndarray):
        cloud = Cloud.from_input(cloud_or_path, meta={"format": "array", "coord_dtype": cloud_or_path.dtype.name})
        input_info = {"path": None, "sha256": hashlib.sha256(np.ascontiguousarray(cloud_or_path).tobytes()).hexdigest()}
    else:
        from laiflow.io import MeshSampling, read

        sampling = MeshSampling(points=mesh_points, spacing=mesh_spacing, seed=seed)
        cloud = read(cloud_or_path, format=format, mesh=sampling)
        input_info = {"path": str(cloud_or_path), "sha256": file_sha256(cloud_or_path)}
    input_info.update(
        {
            "format": cloud.meta.get("format"),
            "n_points": len(cloud),
            "n_input_rows": int(cloud.meta.get("n_input_rows", len(cloud))),
            "n_dropped_nonfinite": int(cloud.meta.get("n_dropped_nonfinite", 0)),
            "offset": [float(x) for x in cloud.offset],
            "mesh": cloud.meta.get("mesh"),
            "columns": cloud.meta.get("columns"),
        }
    )
    options = RunOptions(
        plant_height_m=plant_height,
        scale_m_per_unit=scale,
        up=parse_up(up),
        row_spacing_m=row_spacing,
        plant_spacing_m=plant_spacing,
        ground_area_m2=ground_area,
        seed=seed,
        progress=progress,
    )
    data, ctx, timings = run_flow(flow_obj, cloud, options)
    passes: dict[str, Any] = {"n": 1, "reason": None}
    pot = data.pot
    if pot is not None and options.soil_plane is None and any("ground" in s.stage.provides for s in flow_obj.stages):
        # A potted plant: the first pass found the pot below the stem foot. Run again with the soil
        # through the foot (every ground stage takes RunOptions.soil_plane), so that the pot is soil
        # and the plant height (Eq. 8) starts at its rim.
        first_s, pot_points = sum(timings.values()), pot.n_points
        options = replace(options, soil_plane=pot.plane.coefficients())
        log.info(
            "second pass: the first found %d points below the lowest stem foot (a pot); running the flow %r again "
            "with the soil at that foot",
            pot_points,
            flow_obj.name,
        )
        cloud.reset_labels()
        data, ctx, timings = run_flow(flow_obj, cloud, options)
        data.metrics["pot_first_pass_s"] = first_s
        passes = {
            "n": 2,
            "reason": "pot",
            "first_pass_s": round(first_s, 3),
            "pot_points": int(pot_points),
            "soil_plane": [float(c) for c in pot.plane.coefficients()],
        }
        stems_id = next((st.id for st in flow_obj.stages if st.type == "plants.stems"), "plants.stems")
        ctx.stage_id = stems_id  # the stage that found the pot, not the flow's last one
        found = (
            f"{pot_points} points below the stem foot were cut into leaves by a first pass"
            if pot_points
            else "no plant point comes near the soil plane, the stem foot stands above it (a pot on a table or stand)"
        )
        ctx.warn(
            f"the plants stand in a pot: {found}; the flow ran again with the soil at the stem foot (the pot's "
            "rim), so the pot is ground and the plant height of Eq. 8 is measured from the rim (no pot there? "
            f"--set {stems_id}.below_foot_spacing=null runs the flow once)",
            code="pot",
        )
    return build_result(
        data,
        warnings=ctx.warnings,
        timings=timings,
        provenance=flow_obj.provenance(),
        input_info=input_info,
        options=options,
        passes=passes,
    )
