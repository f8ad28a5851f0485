"""Is a metric scale plausible for maize? The ranges checked, named in every warning.

A wrong scale (a cloud in millimetres read as metres, a plant height given in centimetres)
shows as a plant or a point spacing no maize scan can have. The ranges are physical and
agronomic bounds, not fitted to any data:

- plant height 0.03-4.0 m (``PLAUSIBLE_HEIGHT_M``): from a seedling just past emergence to a
  tall tropical hybrid at tasselling. V1-V2 maize stands 5-15 cm (Abendroth et al. 2011,
  *Corn Growth and Development*, Iowa State Univ. Extension PMR 1009, VE-V2 staging); the lower
  bound 3 cm leaves room for a VE-V1 plant whose first leaf has just unfolded. Temperate hybrids
  reach 2-3 m, tropical ones about 4 m (the upper bound).
- point spacing 0.01-30 mm (``PLAUSIBLE_SPACING_M``): the finest is that of close-range
  structured-light and laser-line scanners on a seedling (tens of micrometres); the coarsest still
  leaves 2-3 points across a mature maize leaf 7-12 cm wide (a terrestrial laser scan of a plot).
"""

from __future__ import annotations

__all__ = ["PLAUSIBLE_HEIGHT_M", "PLAUSIBLE_SPACING_M", "implausible_height", "implausible_scale"]

#: Plausible height of a maize plant above the soil, metres: 0.03 (a VE-V1 seedling; V1-V2 is
#: 5-15 cm, Abendroth et al. 2011, PMR 1009) to 4.0 (a tall tropical hybrid). Agronomy, not fitted.
PLAUSIBLE_HEIGHT_M = (0.03, 4.0)
#: Plausible point spacing of a maize scan, metres: 1e-5 (close-range scanner on a seedling) to
#: 0.03 (2-3 points across a 7-12 cm wide mature leaf). Scanner physics and leaf width, not fitted.
PLAUSIBLE_SPACING_M = (1e-5, 0.03)


def _range(lo_hi: tuple[float, float], factor: float, unit: str) -> str:
    return f"{lo_hi[0] * factor:g}-{lo_hi[1] * factor:g} {unit}"


def implausible_height(height_m: float, scale: float) -> str | None:
    """The warning for a given ``--plant-height`` outside the plausible range, else None."""
    lo, hi = PLAUSIBLE_HEIGHT_M
    if lo <= height_m <= hi:
        return None
    return (
        f"--plant-height {height_m:g} m is outside {_range(PLAUSIBLE_HEIGHT_M, 1, 'm')}, the height of maize from "
        f"seedling to tall hybrid; implied scale {scale:.6g} m/unit: give the height in metres"
    )


def implausible_scale(height_m: float, spacing_m: float, scale: float, *, scale_given: bool) -> str | None:
    """The warning when, at ``scale``, the tallest plant or the point spacing is outside its range, else None.

    Parameters
    ----------
    height_m : float
        The tallest plant's height at this scale, metres.
    spacing_m : float
        The measured point spacing at this scale, metres.
    scale : float
        Metres per input unit.
    scale_given : bool
        Whether ``--plant-height`` or ``--scale`` set the scale (else it was assumed metres).
    """
    h_ok = PLAUSIBLE_HEIGHT_M[0] <= height_m <= PLAUSIBLE_HEIGHT_M[1]
    s_ok = PLAUSIBLE_SPACING_M[0] <= spacing_m <= PLAUSIBLE_SPACING_M[1]
    if h_ok and s_ok:
        return None
    fix = "check --plant-height / --scale" if scale_given else "pass --plant-height or --scale"
    return (
        f"with scale {scale:.6g} m/unit the tallest plant is {height_m:.4g} m "
        f"({'within' if h_ok else 'outside'} {_range(PLAUSIBLE_HEIGHT_M, 1, 'm')}, maize from seedling to tall hybrid) "
        f"and the point spacing {spacing_m * 1000:.3g} mm ({'within' if s_ok else 'outside'} "
        f"{_range(PLAUSIBLE_SPACING_M, 1000, 'mm')}), which is implausible for maize; {fix}"
    )
