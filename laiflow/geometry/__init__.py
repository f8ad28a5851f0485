"""The algorithms of laiflow: pure functions on numpy arrays, one subpackage per step of the paper.

``ground`` (Sec. III-A), ``filters``, ``skeleton`` and ``segment`` (Sec. III-B), ``plants``,
``scale`` (Eq. 8), ``leaf`` (the leaf frame), ``area`` (Sec. III-C/D, Eq. 7); ``_core`` is what they share.
The point spacing, the unit every density-dependent default is expressed in, is public here.
"""

from __future__ import annotations

from laiflow.geometry._core.spacing import point_spacing

__all__ = ["point_spacing"]
