"""The stage contract every built-in and plugin stage follows.

A stage is a class with

- ``name``: ``family.name`` (e.g. ``ground.ransac_plane``), family from :data:`FAMILIES`;
- ``version``: the stage's own version string;
- ``summary``: one line;
- ``Params``: a pydantic model (``extra="forbid"``, every field with a default and a
  description, and a unit where it has one — use :func:`param`);
- ``requires`` / ``provides``: the products it reads and writes (see :data:`PRODUCTS`),
  which flow validation checks before any data is read;
- ``changes_rows``: False (the default) unless it works on a cloud of other rows, which
  its finalizer maps back to the input rows (``voxel.downsample``);
- ``run(data, ctx)``: does the work on a :class:`~laiflow.flow.data.FlowData` and returns it.

Stage modules must import nothing heavy at module level (open3d, pyvista, ...): listing
stages imports every stage class.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from laiflow.errors import StageError

if TYPE_CHECKING:  # pragma: no cover
    from pydantic.config import JsonDict

    from laiflow.flow.context import RunContext
    from laiflow.flow.data import FlowData

__all__ = ["FAMILIES", "NAME_PATTERN", "PRODUCTS", "Stage", "StageParams", "param", "require_points", "warn_unmeasured"]

#: The fixed set of stage families, in pipeline order.
FAMILIES: tuple[str, ...] = (
    "io",
    "voxel",
    "ground",
    "denoise",
    "scale",
    "cluster",
    "skeleton",
    "segment",
    "plants",
    "area",
    "projected",
    "lai",
    "traits",
    "uncertainty",
)

#: Products a stage can require or provide. ``cloud`` is always there.
PRODUCTS: dict[str, str] = {
    "cloud": "the labelled point cloud (always present)",
    "ground": "the soil plane (or the fallback base when the cloud has no ground)",
    "noise": "noise points labelled class 3",
    "scale": "metres per input unit",
    "clusters": "Euclidean clusters of plant points",
    "leaf_area_interval": "an interval of every leaf's, plant's and the scene's leaf area",
    "skeleton": "a 3D skeleton graph per cluster",
    "leaves": "leaf instances (leaf_id per point, midribs) and stem points",
    "plants": "plant instances (plant_id per point, stem bases)",
    "whorl": "whorl leaves: each plant's stem column above its highest leaf, as leaves flagged whorl",
    "leaf_area": "one-sided area per leaf and in total (A_GL)",
    "projected_area": "area of the leaves projected on the soil (A_PGL)",
    "lai": "Leaf Area Index",
    "leaf_traits": "per-leaf traits (length, width, inclination, flags)",
    "plant_traits": "per-plant traits (height, leaf count, leaf area)",
}

NAME_PATTERN = re.compile(r"^([a-z][a-z0-9]*)\.([a-z][a-z0-9_]*)$")


class StageParams(BaseModel):
    """Base of every stage's ``Params`` model: unknown keys are an error, values frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def param(default: Any, description: str, *, unit: str | None = None, **constraints: Any) -> Any:
    """Declare a stage parameter: default, one-line description, unit, constraints.

    ``constraints`` are pydantic's (``ge``, ``gt``, ``le``, ``lt``, ...).
    """
    extra: JsonDict | None = {"unit": unit} if unit else None
    return Field(default, description=description, json_schema_extra=extra, **constraints)


def require_points(stage: str, n: int, need: int, what: str, hint: str) -> None:
    """Raise a one-line StageError when fewer than ``need`` points are left."""
    if n < need:
        raise StageError(stage, f"only {n} {what} left, at least {need} are needed; {hint}")


def warn_unmeasured(ctx: RunContext, failed: list[str], what: str) -> None:
    """One warning ``leaves_unmeasured`` for the leaves in ``failed`` (``"leaf 3 (5 points): why"``), if any.

    ``what`` says what became of them (``"count as 0 m2"``); the first five are named.
    """
    if failed:
        ctx.warn(
            f"{len(failed)} leaves {what}: " + "; ".join(failed[:5]) + (" ..." if len(failed) > 5 else ""),
            code="leaves_unmeasured",
        )


class Stage:
    """Base class of stages. Subclasses set the class attributes and implement ``run``."""

    name: ClassVar[str] = ""
    version: ClassVar[str] = "0"
    summary: ClassVar[str] = ""
    Params: ClassVar[type[StageParams]] = StageParams
    requires: ClassVar[tuple[str, ...]] = ("cloud",)
    provides: ClassVar[tuple[str, ...]] = ()
    #: True for a stage that may replace ``data.cloud`` by a cloud of other rows (e.g. one point
    #: per voxel); it must append to ``data.finalizers`` a function that gives the result one
    #: labelled row per input row again. Every other stage keeps the rows it was given.
    changes_rows: ClassVar[bool] = False
    #: Set by the registry on load: the distribution that provides this stage.
    distribution: ClassVar[str | None] = None

    def __init__(self, params: StageParams | None = None, *, id: str | None = None) -> None:
        self.params = params if params is not None else self.Params()
        self.id = id or self.name

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:  # pragma: no cover
        raise NotImplementedError

    @property
    def family(self) -> str:
        return self.name.split(".", 1)[0]

    def __repr__(self) -> str:
        return f"<stage {self.id} ({self.name} {self.version})>"
