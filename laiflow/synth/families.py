"""Named scene families: the data constants are chosen on (``tune``) and the data they are judged on.

A family is a fixed list of scenes (:class:`SceneSpec`: ``make_scene`` keyword
arguments with shape and scan models by name). ``tune`` is today's generator
(the paper's six experiments, no shape or scan model): the **only** family any
constant of the method may be chosen on. The ``test-*`` families combine the
independent axes of :mod:`laiflow.synth.models` (leaf shape, plant build),
:mod:`laiflow.synth.scan` (how the scene is scanned) and the setting (soil, pot,
plant only); they are for reporting, never for choosing anything.

Seeds keep the roles apart: ``tune`` uses seeds below 1000 (0 is reported; 0-14
were used for tuning before the families existed), each test family its own
block (``test-shape`` 1000+, ``test-scan`` 2000+, ``test-field`` 3000+,
``test-phone`` 4000+). :data:`PERTURBATIONS` moves one axis of a ``tune`` scene
at a time, at two or three levels (``benchmarks/accuracy.py --suite perturb``).

>>> from laiflow.synth.families import SCENE_FAMILIES, family_scenes
>>> sorted(SCENE_FAMILIES)
['test-field', 'test-phone', 'test-scan', 'test-shape', 'tune']
>>> [s.name for s in family_scenes("test-shape")][:2]
['arching-exp2-s1000', 'twisted-exp2-s1001']
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Any

from laiflow.errors import UsageError
from laiflow.synth.models import SHAPE_MODELS, ShapeModel
from laiflow.synth.scan import SCAN_MODELS, ScanModel
from laiflow.synth.scene import SynthScene, make_scene

__all__ = ["PERTURBATIONS", "SCENE_FAMILIES", "Family", "SceneSpec", "family_scenes", "perturbation_scenes"]


@dataclass(frozen=True)
class SceneSpec:
    """One scene of a family: a name and the :func:`~laiflow.synth.make_scene` arguments.

    ``shape`` and ``scan`` may be model names (keys of ``SHAPE_MODELS`` /
    ``SCAN_MODELS``) or models; :meth:`make` resolves them.
    """

    family: str
    name: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def make(self, **overrides: Any) -> SynthScene:
        """Generate the scene (``overrides`` replace keyword arguments, e.g. ``density``)."""
        kw = {**self.kwargs, **overrides}
        shape, scan = kw.get("shape"), kw.get("scan")
        if isinstance(shape, str):
            kw["shape"] = SHAPE_MODELS[shape]
        if isinstance(scan, str):
            kw["scan"] = SCAN_MODELS[scan]
        return make_scene(**kw)

    def describe(self) -> dict[str, Any]:
        """The arguments as plain values (models by name), for JSON and pages."""
        out = {}
        for k, v in self.kwargs.items():
            out[k] = v.name if isinstance(v, ShapeModel) else _scan_name(v) if isinstance(v, ScanModel) else v
        return out


def _scan_name(model: ScanModel) -> str:
    return next((k for k, v in SCAN_MODELS.items() if v == model), model.kind)


@dataclass(frozen=True)
class Family:
    """A named list of scenes and its role: ``tune`` (constants may be chosen on it) or ``test``."""

    name: str
    role: str
    description: str
    scenes: tuple[SceneSpec, ...]


def _specs(family: str, rows: list[tuple[str, dict[str, Any]]]) -> tuple[SceneSpec, ...]:
    return tuple(SceneSpec(family, name, kw) for name, kw in rows)


_TUNE = _specs("tune", [(f"exp{k}-s0", {"layout": f"exp{k}", "seed": 0}) for k in range(1, 7)])

_SHAPE = _specs(
    "test-shape",
    [
        (f"{m}-{lay}-s{seed}", {"layout": lay, "seed": seed, "shape": m})
        for seed, (m, lay) in enumerate(
            [
                ("arching", "exp2"),
                ("twisted", "exp2"),
                ("ruffled", "exp2"),
                ("section", "exp2"),
                ("whorl", "exp2"),
                ("plants", "exp3"),
                ("varied", "exp3"),
            ],
            start=1000,
        )
    ],
)

_SCAN = _specs(
    "test-scan",
    [
        (f"{m}-{lay}-s{seed}", {"layout": lay, "seed": seed, "scan": m})
        for seed, (m, lay) in enumerate(
            [
                ("mvs-pose", "exp2"),
                ("mvs-pose-5mm", "exp2"),
                ("mvs-corr", "exp2"),
                ("mvs-field", "exp3"),
                ("tls", "exp2"),
                ("tls-1", "exp2"),
            ],
            start=2000,
        )
    ],
)

#: Field plots: more plants, denser rows (the ``plants`` model: V3-V12, 10-25 cm in the row),
#: uneven soil (2.5x today's roughness) and density and noise that vary across the plot.
_FIELD = _specs(
    "test-field",
    [
        (
            "grid-3x5-s3000",
            {
                "layout": "grid",
                "rows": 3,
                "plants_per_row": 5,
                "seed": 3000,
                "shape": "plants",
                "soil_roughness_m": 0.02,
            },
        ),
        (
            "row-10-s3001",
            {"layout": "row", "n_plants": 10, "seed": 3001, "shape": "plants", "scan": "mvs-field"},
        ),
    ],
)

_PHONE = _specs(
    "test-phone",
    [
        ("pot-arching-s4000", {"layout": "row", "n_plants": 1, "seed": 4000, "shape": "arching", "setting": "pot"}),
        (
            "plant-only-varied-s4001",
            {"layout": "row", "n_plants": 1, "seed": 4001, "shape": "varied", "setting": "plant_only"},
        ),
        ("soil-today-s4002", {"layout": "row", "n_plants": 1, "seed": 4002}),
        ("pot-whorl-exp2-s4003", {"layout": "exp2", "seed": 4003, "shape": "whorl", "setting": "pot"}),
    ],
)
_PHONE = tuple(replace(s, kwargs={**s.kwargs, "scan": "phone"}) for s in _PHONE)

SCENE_FAMILIES: dict[str, Family] = {
    "tune": Family(
        "tune",
        "tune",
        "today's generator: the paper's six experiments (Fig. 8), ring-camera MVS; the only data constants "
        "are chosen on",
        _TUNE,
    ),
    "test-shape": Family(
        "test-shape",
        "test",
        "leaf shape and plant build: arching and hanging, twisted, ruffled, other cross-sections, whorl and "
        "sheaths, V3-V12 in dense rows, every axis at once",
        _SHAPE,
    ),
    "test-scan": Family(
        "test-scan",
        "test",
        "how the scene is scanned: camera pose error, correlated depth noise, density and noise varying across "
        "the scene, terrestrial laser from one to three stations",
        _SCAN,
    ),
    "test-field": Family(
        "test-field",
        "test",
        "field plots: 10-15 plants of V3-V12, 10-25 cm apart in the row, uneven soil, varying density",
        _FIELD,
    ),
    "test-phone": Family(
        "test-phone",
        "test",
        "phone photogrammetry (sparse, thick, correlated error, holes, fattened edges) of potted, plant-only and "
        "field plants",
        _PHONE,
    ),
}


def family_scenes(name: str) -> list[SceneSpec]:
    """The scenes of family ``name`` (a key of :data:`SCENE_FAMILIES`)."""
    if name not in SCENE_FAMILIES:
        raise UsageError(f"unknown scene family {name!r}: choose one of {', '.join(SCENE_FAMILIES)}")
    return list(SCENE_FAMILIES[name].scenes)


def _level(model: str, name: str, **fields: Any) -> ShapeModel:
    return replace(SHAPE_MODELS[model], name=name, **fields)


#: One axis at a time on a ``tune`` scene: (axis, level, make_scene overrides). Levels of the
#: issue: noise x1.5/x2.5, correlated noise, pose error 2/5 mm, density /4 and /10, droop,
#: twist, ruffles 3/10 mm, plant only, potted.
PERTURBATIONS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("noise", "x1.5", {"noise": 0.003}),
    ("noise", "x2.5", {"noise": 0.005}),
    ("correlated noise", "2-5 mm", {"scan": "mvs-corr"}),
    ("pose error", "2 mm / 0.2 deg", {"scan": "mvs-pose-2mm"}),
    ("pose error", "5 mm / 0.5 deg", {"scan": "mvs-pose-5mm"}),
    ("density", "/4", {"density": 0.25}),
    ("density", "/10", {"density": 0.1}),
    ("droop", "arching, tip 10-30 cm below", {"shape": "arching"}),
    ("twist", "90-360 deg", {"shape": "twisted"}),
    ("ruffles", "3 mm", {"shape": _level("ruffled", "ruffles-3mm", ruffle_amp_m=(0.003, 0.003))}),
    ("ruffles", "10 mm", {"shape": _level("ruffled", "ruffles-10mm", ruffle_amp_m=(0.010, 0.010))}),
    ("setting", "plant only", {"setting": "plant_only"}),
    ("setting", "potted", {"setting": "pot"}),
)


def perturbation_scenes(base: SceneSpec | None = None) -> list[tuple[str, str, SceneSpec]]:
    """(axis, level, scene) of every :data:`PERTURBATIONS` level applied to ``base`` (default: tune exp3)."""
    base = base or next(s for s in _TUNE if s.kwargs["layout"] == "exp3")
    out = []
    for axis, level, over in PERTURBATIONS:
        slug = re.sub(r"[^a-z0-9.]+", "-", f"{axis} {level.split(',')[0]}".replace("/", "div").lower()).strip("-")
        name = f"{base.name}+{slug}"
        out.append((axis, level, SceneSpec("perturb", name, {**base.kwargs, **over})))
    return out
