"""Leaves measured on threads: same answers, same order; plugins only when they say so."""

from __future__ import annotations

import threading

import pytest

import laiflow
import laiflow.stages.area as area
from laiflow.synth import make_scene


@pytest.fixture(scope="module")
def scene():
    s = make_scene(layout="exp2", seed=1, density=0.3, transform=False)
    return s.cloud.input_points, float(s.truth["tallest_plant_height_m"])


def test_threaded_leaves_give_the_serial_answers(scene, monkeypatch):
    pts, h = scene
    monkeypatch.setattr(area, "LEAF_THREADS", 1)
    serial = laiflow.run(pts, plant_height=h, progress=False)
    monkeypatch.setattr(area, "LEAF_THREADS", 2)
    threaded = laiflow.run(pts, plant_height=h, progress=False)
    assert serial.data["n_leaves"] >= 8  # enough leaves for the pool to be used
    assert [l["area_m2"] for l in threaded.data["leaves"]] == [l["area_m2"] for l in serial.data["leaves"]]
    assert threaded.leaf_area_m2 == serial.leaf_area_m2


def test_map_leaves_keeps_order_and_runs_unsafe_estimators_on_one_thread():
    leaves = [laiflow.flow.data.Leaf(id=i) for i in range(20)]
    seen: set[int] = set()

    def fn(leaf):
        seen.add(threading.get_ident())
        return leaf.id

    assert list(area._map_leaves(fn, leaves, threaded=False)) == list(range(20))
    assert seen == {threading.get_ident()}
    assert list(area._map_leaves(fn, leaves, threaded=True)) == list(range(20))
    assert area.AreaStage.thread_safe is False and area.Som.thread_safe is True
