"""Entry-point discovery with fake installed distributions (a .dist-info on sys.path)."""

from __future__ import annotations

import re
import sys
import warnings

import pytest

from laiflow import registry
from laiflow.errors import FlowError, PluginError
from laiflow.flow.spec import load_flow
from laiflow.testing.files import make_dist

GOOD = """
from laiflow.stages.base import Stage, StageParams, param

class Shout(Stage):
    name = "traits.shout"
    version = "9.1"
    summary = "a test stage"
    provides = ("leaf_traits",)

    class Params(StageParams):
        loud: int = param(3, "how loud")

    def run(self, data, ctx):
        return data
"""


@pytest.fixture
def fake_site(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.refresh()
    yield tmp_path
    for mod in [m for m in sys.modules if m.startswith("fake_")]:
        del sys.modules[mod]
    registry.refresh()


def test_builtins_are_entry_points_of_laiflow():
    e = registry.entries()
    for name in ("ground.ransac_plane", "segment.skf", "area.som", "lai.ratio"):
        assert e[name].distribution == "laiflow"
    assert registry.get_stage("area.som").distribution == "laiflow"


#: A parameter's description is one sentence (what it is, its unit); the why goes to docs/method.md.
MAX_DESCRIPTION = 110


def test_builtin_parameter_descriptions_are_one_short_sentence():
    long = []
    for name, entry in registry.entries().items():
        if entry.distribution != "laiflow":
            continue
        for field, info in registry.get_stage(name).Params.model_fields.items():
            text = info.description or ""
            if len(text) > MAX_DESCRIPTION or re.search(r"[a-z)]\. +[A-Z]", text):
                long.append(f"{name}.{field} ({len(text)} characters)")
    assert not long, "descriptions longer than one short sentence: " + ", ".join(long)


def test_discovery_imports_nothing(fake_site):
    make_dist(fake_site, "fake-good", "fake_good", GOOD, {"traits.shout": "fake_good:Shout"})
    registry.refresh()
    assert "traits.shout" in registry.entries()
    assert "fake_good" not in sys.modules  # listing names is metadata only
    cls = registry.get_stage("traits.shout")
    assert cls.version == "9.1" and cls.distribution == "fake-good"


def test_plugin_failing_to_import_warns_at_listing_and_errors_in_a_flow(fake_site):
    make_dist(
        fake_site,
        "fake-broken",
        "fake_broken",
        "raise RuntimeError('boom at import')\n",
        {"traits.broken": "fake_broken:Nope"},
    )
    registry.refresh()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        infos = {i.name: i for i in registry.list_stages()}
    assert infos["traits.broken"].error
    assert any("fake-broken" in str(w.message) and "boom at import" in str(w.message) for w in caught)
    with pytest.raises(PluginError) as exc:
        registry.get_stage("traits.broken")
    assert "fake-broken" in str(exc.value) and "RuntimeError: boom at import" in str(exc.value)
    assert isinstance(exc.value.__cause__, RuntimeError)
    flow = {"laiflow": 1, "name": "t", "stages": [{"type": "traits.broken"}]}
    with pytest.raises(FlowError, match="fake-broken"):
        load_flow(flow)


def test_two_distributions_offering_one_name(fake_site):
    make_dist(fake_site, "fake-one", "fake_one", GOOD, {"traits.shout": "fake_one:Shout"})
    make_dist(fake_site, "fake-two", "fake_two", GOOD, {"traits.shout": "fake_two:Shout"})
    registry.refresh()
    with pytest.raises(PluginError) as exc:
        registry.get_stage("traits.shout")
    assert "fake-one" in str(exc.value) and "fake-two" in str(exc.value)


def test_contract_violations_are_reported(fake_site):
    make_dist(
        fake_site,
        "fake-bad",
        "fake_bad",
        GOOD.replace('name = "traits.shout"', 'name = "other.name"'),
        {"traits.shout": "fake_bad:Shout", "badfamily.x": "fake_bad:Shout"},
    )
    registry.refresh()
    with pytest.raises(PluginError, match="entry point is named"):
        registry.get_stage("traits.shout")


def test_unknown_and_known_provider_messages():
    with pytest.raises(PluginError, match=r"did you mean 'area\.som'"):
        registry.get_stage("area.somm")
    msg = registry.unknown_stage_message("area.poisson_mesh")
    if "area.poisson_mesh" not in registry.entries():
        assert "pip install laiflow-poisson" in msg
