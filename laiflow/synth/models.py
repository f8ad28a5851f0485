"""Named models of leaf shape and plant build for :func:`laiflow.synth.make_scene` (``shape=``).

A :class:`ShapeModel` says, for each axis of leaf shape and plant build, the
range its values are drawn from. A field left at None keeps today's law (the
generator the method's constants were tuned on, described in
:mod:`laiflow.synth.plant`); so ``ShapeModel(name="today")`` *is* today's
generator, bit for bit, and a model that sets one field perturbs that axis
alone. Ranges are ``(lo, hi)`` tuples drawn uniformly per leaf (per plant for
plant fields, per scene for ``stages`` and ``in_row_spacing_m``).

Every draw of a model comes from the scene's ``shape`` seed stream, in a fixed
order and a fixed number per leaf and per plant, whatever the model: today's
draws (stream ``plants``) are made as before, so two models differing in one
field give the same plants apart from that field.

========================  ===========================  =====================================================
field                     today (None)                 meaning
========================  ===========================  =====================================================
``widest_at``             U(0.55, 0.65)                position of the maximum width, relative to the length
``collar_width``          U(0.30, 0.45)                width at the collar, relative to the maximum width
``tip_shape``             0                            0 pointed ... 1 blunt (rounded)
``tip_angle_deg``         150 - 55 rank + N(0, 8)      angle of the midrib's tip from the vertical (above 90
                                                       it points down, 180 straight down): in the upper half
                                                       of the range for the bottom leaf, the lower half for
                                                       the top one (linear in rank); at least the insertion
                                                       angle + 5
``tip_drop_m``            (from the droop power)       drop of the tip below the midrib's highest point, for
                                                       blades whose tip angle is 120 deg or more: the droop
                                                       power is solved for it (less when the blade is too
                                                       short, or too low above the soil, to drop that far)
``twist_deg``             U(-35, 35), linear           total twist about the midrib (magnitude; the sign is
                                                       random)
``twist_centre``          linear in u                  the twist concentrated around this relative position
``twist_width``           --                           ... over this relative width (tanh step)
``ruffle_amp_m``          none                         margin-ruffle amplitude at the margin, metres
``ruffle_wavelength_m``   --                           their wavelength along the midrib (each half +-10 %)
``ruffle_from``           --                           relative half-width where they start (they grow as
                                                       the square toward the margin)
``width_asymmetry``       0                            one half spans (1 + a) / 2 of the width, the other
                                                       (1 - a) / 2 (magnitude; the side is random)
``fold_asymmetry_deg``    0                            the halves' fold angles differ by this (signed at
                                                       random)
``curl_deg``              none                         margin curl: the outer part of each half turns up by
                                                       this angle
``curl_width``            --                           ... over this share of the half-width
``midrib_ridge_m``        none                         midrib ridge (> 0) or groove (< 0) on the upper side
``midrib_ridge_width_m``  --                           its half-width (Gaussian), metres
``whorl_leaves``          (0, 0)                       rolled and cupped whorl leaves above the stage's
                                                       leaves (integers, inclusive): the top one rolled,
                                                       the others cupped
``rolled_deg``            --                           cross-section turn of a rolled whorl leaf (> 360: its
                                                       halves overlap)
``cupped_deg``            --                           cross-section turn of a cupped whorl leaf
``whorl_length``          --                           whorl leaf length relative to the plant's longest
``sheaths``               False                        leaf sheaths wrap the stem below every blade (stem class)
``resting_share``         0                            share of the blades with a blade of their own side two
                                                       ranks below that are bent down until they rest on it
``stages``                5-10 (one per scene)         V stages (integers, inclusive), one per scene; the
                                                       plant has the stage's leaves plus its whorl leaves
``stem_diameter_m``       U(0.016, 0.024)              stem diameter at the foot, metres: at
                                                       ``0.6 t + 0.4 U(0, 1)`` of the range, ``t`` from 0
                                                       at V3 to 1 at V12 (thicker with the stage)
``in_row_spacing_m``      0.2                          plant spacing along the row, metres (one per scene)
========================  ===========================  =====================================================

``SHAPE_MODELS`` holds the named models: ``today``; one axis each:
``arching`` (midribs that arch over and hang), ``twisted`` (up to a full turn,
concentrated mid-blade), ``ruffled`` (margin ruffles), ``section``
(asymmetric, curled, ridged cross-sections), ``whorl`` (rolled and cupped
whorl leaves, sheaths, leaves resting on each other) and ``plants`` (V3-V12,
thin to thick stems, rows down to 10 cm); and ``varied``, every axis at once.
Make a level of one axis with :func:`dataclasses.replace`, e.g.
``replace(SHAPE_MODELS["today"], name="ruffles-3mm", ruffle_amp_m=(0.003, 0.003))``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from laiflow.errors import UsageError

__all__ = ["SHAPE_MODELS", "Range", "ShapeModel"]

Range = tuple[float, float]

#: Physical bounds each range must lie in (checked when a model is made).
_BOUNDS: dict[str, Range] = {
    "widest_at": (0.2, 0.8),
    "collar_width": (0.05, 1.0),
    "tip_shape": (0.0, 1.0),
    "tip_angle_deg": (0.0, 190.0),
    "tip_drop_m": (0.0, 1.0),
    "twist_deg": (0.0, 720.0),
    "twist_centre": (0.0, 1.0),
    "twist_width": (0.02, 2.0),
    "ruffle_amp_m": (0.0, 0.03),
    "ruffle_wavelength_m": (0.01, 0.5),
    "ruffle_from": (0.0, 0.95),
    "width_asymmetry": (0.0, 0.6),
    "fold_asymmetry_deg": (0.0, 60.0),
    "curl_deg": (0.0, 270.0),
    "curl_width": (0.05, 0.4),
    "midrib_ridge_m": (-0.01, 0.01),
    "midrib_ridge_width_m": (0.001, 0.02),
    "whorl_leaves": (0, 4),
    "rolled_deg": (360.0, 900.0),
    "cupped_deg": (30.0, 330.0),
    "whorl_length": (0.05, 1.0),
    "stages": (3, 20),
    "stem_diameter_m": (0.002, 0.05),
    "in_row_spacing_m": (0.05, 1.0),
}


@dataclass(frozen=True)
class ShapeModel:
    """Ranges of leaf-shape and plant-build parameters; None keeps today's law.

    See the table in :mod:`laiflow.synth.models` for every field, its unit and
    today's law. Raises :class:`~laiflow.errors.UsageError` when a range is
    reversed or outside its physical bounds.
    """

    name: str
    widest_at: Range | None = None
    collar_width: Range | None = None
    tip_shape: Range | None = None
    tip_angle_deg: Range | None = None
    tip_drop_m: Range | None = None
    twist_deg: Range | None = None
    twist_centre: Range | None = None
    twist_width: Range = (0.08, 0.25)
    ruffle_amp_m: Range | None = None
    ruffle_wavelength_m: Range = (0.03, 0.10)
    ruffle_from: Range = (0.4, 0.7)
    width_asymmetry: Range | None = None
    fold_asymmetry_deg: Range | None = None
    curl_deg: Range | None = None
    curl_width: Range = (0.10, 0.20)
    midrib_ridge_m: Range | None = None
    midrib_ridge_width_m: Range = (0.003, 0.006)
    whorl_leaves: tuple[int, int] = (0, 0)
    rolled_deg: Range = (400.0, 560.0)
    cupped_deg: Range = (120.0, 240.0)
    whorl_length: Range = (0.25, 0.55)
    sheaths: bool = False
    resting_share: float = 0.0
    stages: tuple[int, int] | None = None
    stem_diameter_m: Range | None = None
    in_row_spacing_m: Range | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if f.name not in _BOUNDS or val is None:
                continue
            lo, hi = _BOUNDS[f.name]
            if len(val) != 2 or not lo <= val[0] <= val[1] <= hi:
                raise UsageError(
                    f"shape model {self.name!r}: {f.name} must be a (lo, hi) range with "
                    f"{lo} <= lo <= hi <= {hi}, got {val}"
                )
        if not 0.0 <= self.resting_share <= 1.0:
            raise UsageError(f"shape model {self.name!r}: resting_share must be in [0, 1], got {self.resting_share}")

    def to_dict(self) -> dict[str, Any]:
        """The model as a JSON-able dict (ranges as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


_TODAY = ShapeModel(name="today")

SHAPE_MODELS: dict[str, ShapeModel] = {
    "today": _TODAY,
    "arching": ShapeModel(name="arching", tip_angle_deg=(150.0, 180.0), tip_drop_m=(0.10, 0.30)),
    "twisted": ShapeModel(name="twisted", twist_deg=(90.0, 360.0), twist_centre=(0.3, 0.7), twist_width=(0.08, 0.25)),
    "ruffled": ShapeModel(
        name="ruffled", ruffle_amp_m=(0.003, 0.010), ruffle_wavelength_m=(0.03, 0.10), ruffle_from=(0.4, 0.7)
    ),
    "section": ShapeModel(
        name="section",
        width_asymmetry=(0.0, 0.2),
        fold_asymmetry_deg=(0.0, 20.0),
        curl_deg=(30.0, 150.0),
        curl_width=(0.10, 0.20),
        midrib_ridge_m=(-0.003, 0.003),
    ),
    "whorl": ShapeModel(name="whorl", whorl_leaves=(1, 2), sheaths=True, resting_share=0.5),
    "plants": ShapeModel(
        name="plants",
        stages=(3, 12),
        whorl_leaves=(1, 2),
        stem_diameter_m=(0.005, 0.025),
        in_row_spacing_m=(0.10, 0.25),
    ),
    "varied": ShapeModel(
        name="varied",
        widest_at=(0.3, 0.7),
        collar_width=(0.2, 0.6),
        tip_shape=(0.0, 1.0),
        tip_angle_deg=(40.0, 180.0),
        tip_drop_m=(0.10, 0.30),
        twist_deg=(0.0, 360.0),
        twist_centre=(0.3, 0.7),
        twist_width=(0.08, 0.5),
        ruffle_amp_m=(0.0, 0.010),
        width_asymmetry=(0.0, 0.2),
        fold_asymmetry_deg=(0.0, 20.0),
        curl_deg=(0.0, 150.0),
        midrib_ridge_m=(-0.003, 0.003),
        whorl_leaves=(1, 2),
        sheaths=True,
        resting_share=0.5,
        stages=(3, 12),
        stem_diameter_m=(0.005, 0.025),
        in_row_spacing_m=(0.10, 0.25),
    ),
}
