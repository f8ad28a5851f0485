"""The Examples sections of laiflow.geometry's docstrings run as written (doctest).

Every module of the package is searched; each public entry point listed below must carry an
example, so a subpackage's reference cannot lose its examples unnoticed.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import numpy as np
import pytest

import laiflow.geometry

#: The deprecated re-export warns on import and holds no code of its own.
SKIP = {"laiflow.geometry.spacing"}

MODULES = sorted(
    m.name for m in pkgutil.walk_packages(laiflow.geometry.__path__, "laiflow.geometry.") if m.name not in SKIP
)

#: Public entry points of each subpackage that must show an example (module, name).
ENTRY_POINTS = [
    ("_core.spacing", "point_spacing"),
    ("_core.graph", "neighbourhood_graph"),
    ("_core.graph", "geodesic_from"),
    ("_core.thinning", "thin_to_budget"),
    ("_core.voxel", "voxel_downsample"),
    ("_core.delaunay2d", "delaunay"),
    ("_core.knn2d", "knn_self_2d"),
    ("filters.clusters", "euclidean_clusters"),
    ("filters.outliers", "statistical_outliers"),
    ("filters.outliers", "radius_outliers"),
    ("filters.colour", "excess_green"),
    ("filters.colour", "otsu_threshold"),
    ("ground.plane", "fit_ground_plane"),
    ("scale.height", "heights_above_plane"),
    ("scale.height", "reconstructed_plant_height"),
    ("scale.height", "scale_from_height"),
    ("scale.height", "soil_level_near"),
    ("skeleton.level_sets", "build_skeleton"),
    ("segment.skf", "kalman_model"),
    ("segment.skf", "skf_midribs"),
    ("segment.leaves", "segment_leaves"),
    ("segment.fragments", "merge_fragments"),
    ("plants.stems", "find_stems"),
    ("plants.stems", "assign_plants"),
    ("leaf.fit", "fit_leaf"),
    ("leaf.working_set", "working_set"),
    ("leaf.margins", "robust_end"),
    ("leaf.margins", "band_edges"),
    ("leaf.outline", "fit_once"),
    ("leaf.outline", "flattened_area"),
    ("leaf.traits", "leaf_traits"),
    ("leaf.traits", "allometric_area"),
    ("area.som", "leaf_surface_area"),
    ("area.kohonen", "kohonen_area"),
    ("area.lattice", "lattice_area"),
    ("area.batch_som", "default_shape"),
    ("area.projected", "project_to_plane"),
    ("area.projected", "occupancy_area"),
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name: str) -> None:
    module = importlib.import_module(name)
    tests = doctest.DocTestFinder(exclude_empty=True).find(module, name, globs={"np": np, **vars(module)})
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for test in tests:
        runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)


@pytest.mark.parametrize(("module", "name"), ENTRY_POINTS)
def test_entry_point_has_an_example(module: str, name: str) -> None:
    obj = getattr(importlib.import_module(f"laiflow.geometry.{module}"), name)
    assert ">>>" in (obj.__doc__ or ""), f"laiflow.geometry.{module}.{name} has no Examples section"
