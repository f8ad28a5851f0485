"""Leaves measured on threads: same answers, same order; plugins only when they say so."""

from __future__ import annotations

import threading
import time

import pytest

import laiflow
import laiflow.stages.area as area
from laiflow.synth import make_scene
from laiflow.testing import make_flow_data, make_run_context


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


class _Counting(area.AreaStage):
    """An estimator that records the thread of each leaf it measures; area = its leaf's id."""

    name = "area.counting"
    version = "1.0"
    summary = "test estimator"

    def estimate(self, points, leaf, data, ctx):  # type: ignore[no-untyped-def]
        self.seen.add(threading.get_ident())
        time.sleep(0.001)  # long enough for a second thread to take a leaf
        return float(leaf.id), None, {}


@pytest.mark.parametrize("thread_safe", [False, True])
def test_leaves_keep_their_order_and_unsafe_estimators_run_on_one_thread(thread_safe, monkeypatch):
    monkeypatch.setattr(area, "LEAF_THREADS", 2)
    monkeypatch.setattr(area, "available_cores", lambda: 2)
    data = make_flow_data(("disc",) * 20, n_points=50, rng=0).data
    stage = type("Counting", (_Counting,), {"thread_safe": thread_safe})(id="count")
    stage.seen = set()
    out = stage.run(data, make_run_context())
    assert [l["id"] for l in out.estimators["count"]["leaves"]] == list(range(20))
    assert [l["area_m2"] for l in out.estimators["count"]["leaves"]] == [float(i) for i in range(20)]
    assert len(stage.seen) == (2 if thread_safe else 1)
    assert (stage.seen == {threading.get_ident()}) is not thread_safe
    assert area.AreaStage.thread_safe is False and area.Som.thread_safe is True
