"""Flow loading and validation: every problem at once, with its place and hints."""

from __future__ import annotations

import pytest

from laiflow.errors import FlowError
from laiflow.flow.spec import builtin_flows, load_flow


def flow(*stages, **top):
    doc = {"laiflow": 1, "name": "t", "description": "", "stages": list(stages)}
    doc.update(top)
    return doc


INVALID = [
    (
        "unknown top key",
        flow({"type": "ground.ransac_plane"}, stagez=[]),
        ["stagez: unknown key; did you mean 'stages'?"],
    ),
    ("wrong format version", flow({"type": "ground.ransac_plane"}, laiflow=2), ["laiflow: must be 1"]),
    ("no stages", flow(), ["stages: required"]),
    ("stage without type", flow({"threshold_spacing": 2}), ["stages[0]: missing 'type'"]),
    (
        "unknown stage type",
        flow({"type": "ground.ransac_plan"}),
        ["stages[0] (ground.ransac_plan): unknown stage type", "did you mean 'ground.ransac_plane'"],
    ),
    (
        "unknown parameter",
        flow({"type": "ground.ransac_plane", "threshold_spacin": 2}),
        ["stages[0] (ground.ransac_plane).threshold_spacin: unknown parameter; did you mean 'threshold_spacing'?"],
    ),
    (
        "wrong type",
        flow({"type": "ground.ransac_plane", "iterations": "many"}),
        ["stages[0] (ground.ransac_plane).iterations:", "'many'"],
    ),
    (
        "out of range",
        flow({"type": "ground.ransac_plane", "threshold_spacing": -1}),
        ["threshold_spacing: Input should be greater than 0"],
    ),
    (
        "missing input product",
        flow({"type": "area.som"}),
        ["stages[0] (area.som): needs scale, leaves but no earlier stage provides them"],
    ),
    (
        "duplicate id",
        flow({"type": "ground.ransac_plane"}, {"type": "ground.ransac_plane"}),
        ["stages[1] (ground.ransac_plane).id: 'ground.ransac_plane' is used twice"],
    ),
    (
        "inputs to a later stage",
        flow(
            {"type": "ground.ransac_plane", "inputs": ["later"]}, {"type": "denoise.statistical_outlier", "id": "later"}
        ),
        ["inputs: 'later' is not the id of an earlier stage"],
    ),
    ("not a mapping", ["a", "b"], ["a flow is a YAML mapping"]),
]


@pytest.mark.parametrize("label, doc, fragments", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_flows(label, doc, fragments):
    with pytest.raises(FlowError) as exc:
        load_flow(doc) if isinstance(doc, dict) else load_flow_text(doc)
    text = str(exc.value)
    for frag in fragments:
        assert frag in text, f"{frag!r} not in:\n{text}"


def load_flow_text(obj):
    import tempfile

    import yaml

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        yaml.safe_dump(obj, fh)
    return load_flow(fh.name)


def test_all_problems_reported_at_once():
    doc = flow({"type": "ground.ransac_plane", "bogus": 1}, {"type": "nope.stage"}, {"type": "area.som", "rows": 0})
    with pytest.raises(FlowError) as exc:
        load_flow(doc)
    assert len(exc.value.problems) >= 3


def test_invalid_yaml_names_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("laiflow: 1\nname: x\nstages:\n  - type: [unclosed\n")
    with pytest.raises(FlowError, match=r"invalid YAML at line \d+"):
        load_flow(p)


def test_missing_flow_file_lists_builtins():
    with pytest.raises(FlowError, match="neither a built-in flow"):
        load_flow("no-such-flow.yaml")


def test_builtin_flows_are_valid():
    flows = builtin_flows()
    assert "paper" in flows
    for name in flows:
        f = load_flow(name)
        assert f.stages


def test_overrides_apply_and_unknown_targets_fail():
    f = load_flow("paper", overrides=["area.som.rows=24", "area.som.cols=7"])
    som = next(s for s in f.stages if s.type == "area.som")
    assert som.params["rows"] == 24 and som.params["cols"] == 7
    with pytest.raises(FlowError, match=r"no stage 'area.somm' in this flow; did you mean 'area.som'"):
        load_flow("paper", overrides=["area.somm.rows=24"])
    with pytest.raises(FlowError, match=r"expected stage.param=value"):
        load_flow("paper", overrides=["rows24"])


def test_provenance_carries_versions_and_params():
    prov = load_flow("paper").provenance()
    assert prov["name"] == "paper" and len(prov["sha256"]) == 64
    st = prov["stages"][0]
    assert (
        st["type"] == "ground.ransac_plane" and st["distribution"] == "laiflow" and "threshold_spacing" in st["params"]
    )
