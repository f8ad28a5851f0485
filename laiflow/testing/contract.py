"""Check a stage class against the stage contract (see :mod:`laiflow.stages.base`)."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import BaseModel

from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData
from laiflow.stages.base import FAMILIES, NAME_PATTERN, PRODUCTS, Stage

__all__ = ["assert_stage_contract", "contract_problems"]

DataFactory = Callable[[], FlowData]


def _one_line(exc: BaseException) -> str:
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())


def _static_problems(cls: Any) -> list[str]:
    if not (isinstance(cls, type) and issubclass(cls, Stage)):
        return [f"{cls!r} is not a subclass of laiflow.stages.base.Stage"]
    out: list[str] = []
    m = NAME_PATTERN.match(cls.name or "")
    if not m:
        out.append(f"name {cls.name!r} is not 'family.name' (lower case, e.g. area.poisson_mesh)")
    elif m.group(1) not in FAMILIES:
        out.append(f"family {m.group(1)!r} of {cls.name!r} is not one of {', '.join(FAMILIES)}")
    if not isinstance(cls.version, str) or not cls.version.strip():
        out.append("version is empty; set version = '1.0'")
    if not isinstance(cls.summary, str) or not cls.summary.strip():
        out.append("summary is empty; give a one-line summary")
    elif "\n" in cls.summary:
        out.append("summary spans several lines; keep it to one")
    if not isinstance(cls.changes_rows, bool):
        out.append(f"changes_rows is {cls.changes_rows!r}; set it to True or False")
    for attr in ("requires", "provides"):
        for product in getattr(cls, attr):
            if product not in PRODUCTS:
                out.append(f"{attr} names unknown product {product!r} (known: {', '.join(PRODUCTS)})")
    params = cls.Params
    if not (isinstance(params, type) and issubclass(params, BaseModel)):
        return out + ["Params is not a pydantic model; subclass laiflow.stages.base.StageParams"]
    if params.model_config.get("extra") != "forbid":
        out.append("Params accepts unknown keys; set model_config extra='forbid' (subclass StageParams)")
    for fname, field in params.model_fields.items():
        if field.is_required():
            out.append(f"parameter {fname!r} has no default; every parameter needs one")
        if not (field.description or "").strip():
            out.append(f"parameter {fname!r} has no description; declare it with param(default, 'what it does')")
    try:
        params()
    except Exception as exc:
        out.append(f"Params() with the defaults fails: {type(exc).__name__}: {_one_line(exc)}")
    return out


def _fingerprint(data: FlowData) -> dict[str, Any]:
    c = data.cloud
    g = data.ground
    return {
        "cls": c.cls.copy(),
        "leaf_id": c.leaf_id.copy(),
        "plant_id": c.plant_id.copy(),
        "ground": None
        if g is None
        else (np.round(np.asarray(g.normal, float), 9).tolist(), round(float(g.offset), 9), g.found),
        "scale": data.scale_m_per_unit,
        "estimators": copy.deepcopy(data.estimators),
        "metrics": {k: v for k, v in data.metrics.items() if isinstance(v, (int, float, str, bool))},
        "leaves": {i: (lf.area_m2, lf.length_m, lf.max_width_m) for i, lf in data.leaves.items()},
    }


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return bool(a == b)


def _run_problems(cls: type[Stage], factory: DataFactory, seed: int) -> list[str]:
    out: list[str] = []
    prints = []
    for _ in range(2):
        data = factory()
        n = len(data.cloud)
        ctx = RunContext(options=RunOptions(seed=seed, progress=False), stage_id=cls.name)
        try:
            res = cls().run(data, ctx)
        except Exception as exc:
            return [f"run() on the synthetic input raised {type(exc).__name__}: {_one_line(exc)}"]
        res = data if res is None else res
        if not isinstance(res, FlowData):
            return [f"run() returned {type(res).__name__}, not FlowData"]
        if cls.changes_rows:
            # it may work on other rows; after its finalizers every input row has its labels again
            try:
                for finish in reversed(res.finalizers):
                    res = finish(res)
            except Exception as exc:
                return [f"a finalizer of run() raised {type(exc).__name__}: {_one_line(exc)}"]
            if not isinstance(res, FlowData):
                return [f"a finalizer of run() returned {type(res).__name__}, not FlowData"]
        for label in ("cls", "leaf_id", "plant_id"):
            if getattr(res.cloud, label).shape != (n,):
                out.append(
                    f"run() changed the length of the label {label!r}; a stage never drops rows"
                    if not cls.changes_rows
                    else f"the label {label!r} has {len(getattr(res.cloud, label))} rows, not {n}, after the "
                    "finalizers; a stage with changes_rows = True appends to data.finalizers one that "
                    "restores every input row"
                )
        if out:
            return out
        prints.append(_fingerprint(res))
    diff = [k for k in prints[0] if not _same(prints[0][k], prints[1][k])]
    if diff:
        out.append(f"two runs with seed {seed} differ in {', '.join(diff)}; draw every random number from ctx.rng()")
    if "ground" in cls.provides:
        out += _soil_plane_problems(cls, factory, seed)
    return out


def _soil_plane_problems(cls: type[Stage], factory: DataFactory, seed: int) -> list[str]:
    """A stage that provides ``ground`` takes ``RunOptions.soil_plane`` when it is given."""
    data = factory()
    pts = data.cloud.points
    normal = np.array([0.05, 0.02, 1.0]) / np.linalg.norm([0.05, 0.02, 1.0])
    # a plane no search would find: tilted, through the middle of the cloud
    nx, ny, nz = (float(x) for x in normal)
    plane = (nx, ny, nz, -float(normal @ pts.mean(axis=0)))
    ctx = RunContext(options=RunOptions(seed=seed, progress=False, soil_plane=plane), stage_id=cls.name)
    try:
        res = cls().run(data, ctx)
    except Exception as exc:
        return [f"run() with RunOptions.soil_plane given raised {type(exc).__name__}: {_one_line(exc)}"]
    g = (data if res is None else res).ground
    if g is None or not g.found or not np.allclose([*np.asarray(g.normal, float), g.offset], plane, rtol=0, atol=1e-9):
        return [
            "given RunOptions.soil_plane, run() did not take it as data.ground; a stage that provides ground "
            "takes the given plane (laiflow.run's second pass over a potted plant): GroundPlane.given(plane)"
        ]
    return []


def contract_problems(stage_cls: type[Stage], *, data_factory: DataFactory | None = None, seed: int = 0) -> list[str]:
    """Every way ``stage_cls`` breaks the stage contract (empty list: none).

    Parameters
    ----------
    stage_cls : type
        The stage class.
    data_factory : callable, optional
        Returns a fresh :class:`FlowData` the stage can run on (called twice); with it
        the stage is run twice with the same seed and must give identical labels and
        products, and must keep every row.
    seed : int
        The run seed.
    """
    out = _static_problems(stage_cls)
    if data_factory is not None and not out:
        out += _run_problems(stage_cls, data_factory, seed)
    return out


def assert_stage_contract(stage_cls: type[Stage], *, data_factory: DataFactory | None = None, seed: int = 0) -> None:
    """Fail with every contract problem of ``stage_cls`` listed, or pass silently.

    Checks: ``name`` is ``family.name`` with a known family; ``version`` and ``summary``
    (one line) are set; ``Params`` forbids unknown keys, every parameter has a default and
    a description, the defaults validate; ``requires``/``provides`` name known products;
    ``changes_rows`` is a bool; and, given ``data_factory``, two runs with one seed agree
    and keep every row (a stage with ``changes_rows = True``: once its finalizers ran), and
    a stage that provides ``ground`` takes ``RunOptions.soil_plane`` as ``data.ground``.

    Raises
    ------
    AssertionError
        Listing each problem on its own line.
    """
    problems = contract_problems(stage_cls, data_factory=data_factory, seed=seed)
    if problems:
        name = getattr(stage_cls, "name", None) or getattr(stage_cls, "__name__", repr(stage_cls))
        raise AssertionError(f"stage {name} breaks the stage contract:\n" + "\n".join(f"  - {p}" for p in problems))
