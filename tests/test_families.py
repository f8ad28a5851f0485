"""Scene families (laiflow.synth.families) and `laiflow synth --family`."""

from __future__ import annotations

import json

import pytest

from laiflow.errors import UsageError
from laiflow.synth.families import PERTURBATIONS, SCENE_FAMILIES, family_scenes, perturbation_scenes


def test_the_tune_family_is_todays_generator_and_the_only_tune_role():
    assert [f.name for f in SCENE_FAMILIES.values() if f.role == "tune"] == ["tune"]
    for spec in family_scenes("tune"):
        assert set(spec.kwargs) == {"layout", "seed"}  # no shape, scan or setting: today's generator
        assert spec.kwargs["seed"] < 1000


def test_test_families_use_their_own_seed_blocks_and_never_the_tune_seeds():
    blocks = {"test-shape": 1000, "test-scan": 2000, "test-field": 3000, "test-phone": 4000}
    names = set()
    for fam, lo in blocks.items():
        assert SCENE_FAMILIES[fam].role == "test"
        for spec in family_scenes(fam):
            assert lo <= spec.kwargs["seed"] < lo + 1000
            names.add(spec.name)
    assert len(names) == sum(len(family_scenes(f)) for f in blocks)  # unique names


def test_test_phone_is_sparse_and_has_pots_and_plant_only_clouds():
    specs = family_scenes("test-phone")
    assert {s.kwargs.get("setting", "soil") for s in specs} == {"soil", "pot", "plant_only"}
    assert all(s.kwargs["scan"] == "phone" for s in specs)
    scene = specs[1].make()  # plant only, one plant
    assert scene.truth["setting"] == "plant_only"
    assert 2_000 <= len(scene.cloud) <= 30_000


def test_unknown_family_is_a_one_line_error():
    with pytest.raises(UsageError, match="unknown scene family 'nope': choose one of tune, test-shape"):
        family_scenes("nope")


def test_perturbations_move_one_axis_of_the_tune_scene():
    base = next(s for s in family_scenes("tune") if s.kwargs["layout"] == "exp3")
    levels = perturbation_scenes()
    assert len(levels) == len(PERTURBATIONS)
    assert len({s.name for _, _, s in levels}) == len(levels)
    for _, _, spec in levels:
        moved = {k for k in spec.kwargs if spec.kwargs[k] != base.kwargs.get(k)}
        assert len(moved) == 1, moved
        assert "/" not in spec.name


def test_synth_family_writes_every_scene_with_its_truth(tmp_path, capsys, monkeypatch):
    from laiflow.cli import main
    from laiflow.synth import families

    # a family of two small scenes (the named families are checked above; this is the command)
    specs = tuple(
        families.SceneSpec("test-tiny", f"tiny-{i}", {"layout": "row", "n_plants": 1, "seed": 5000 + i, **kw})
        for i, kw in enumerate([{"setting": "plant_only"}, {"scan": "phone", "setting": "pot"}])
    )
    monkeypatch.setitem(
        families.SCENE_FAMILIES, "test-tiny", families.Family("test-tiny", "test", "two small scenes", specs)
    )
    assert main(["synth", "--family", "test-tiny", "--density", "0.3", str(tmp_path / "tiny")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("family test-tiny (test): two small scenes")
    for spec in specs:
        truth = json.loads((tmp_path / "tiny" / f"{spec.name}.truth.json").read_text())
        assert truth["setting"] == spec.kwargs["setting"]
        assert f"wrote {tmp_path / 'tiny' / spec.name}.ply" in out


def test_synth_family_refuses_a_file_and_conflicting_options(tmp_path, capsys):
    from laiflow.cli import main

    assert main(["synth", "--family", "tune", str(tmp_path / "x.ply")]) != 0
    assert "with --family, OUT is a folder" in capsys.readouterr().err
    assert main(["synth", "--family", "tune", "--plants", "3", str(tmp_path / "d")]) != 0
    assert "drop --plants" in capsys.readouterr().err


def test_synth_single_scene_with_models(tmp_path, capsys):
    from laiflow.cli import main

    assert main(["synth", str(tmp_path / "a.ply"), "--plants", "1", "--shape", "arching", "--setting", "pot"]) == 0
    truth = json.loads((tmp_path / "a.truth.json").read_text())
    assert (truth["shape_model"], truth["setting"]) == ("arching", "pot")
    assert main(["synth", str(tmp_path / "b.ply"), "--scan", "nope"]) != 0
    assert "--scan 'nope' is not a model: choose one of mvs" in capsys.readouterr().err
