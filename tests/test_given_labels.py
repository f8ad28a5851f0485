"""Leaves measured from a given segmentation: ``--flow measure``, its label stages, every reader's label columns."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import laspy
import numpy as np
import pytest

import laiflow
from laiflow.cli import main
from laiflow.cloud import Cloud, PointClass
from laiflow.errors import StageError, UsageError
from laiflow.geometry.ground.labelled import labelled_soil_plane
from laiflow.io import read
from laiflow.io.ply import read_ply
from laiflow.stages.given_labels import integer_columns, label_values
from laiflow.synth import make_scene
from laiflow.testing.fixtures import make_flow_data

LEAF_IDS = (7, 42, 1000)  # given ids, not contiguous and not from 0
PLANT_IDS = (5, 5, 9)


def _small_labelled() -> dict[str, np.ndarray]:
    """Three leaves above flat soil, as columns: x, y, z, leaf (LEAF_IDS, -1 soil), plant, class."""
    data = make_flow_data(("flat_strip", "disc", "maize_blade"), n_points=700, soil_points=1500, rng=3).data
    c = data.cloud
    leaf = np.full(len(c), -1, dtype=np.int32)
    plant = np.full(len(c), -1, dtype=np.int32)
    for k, (lid, pid) in enumerate(zip(LEAF_IDS, PLANT_IDS)):
        leaf[c.leaf_id == k] = lid
        plant[c.leaf_id == k] = pid
    return {
        "x": c.points[:, 0],
        "y": c.points[:, 1],
        "z": c.points[:, 2],
        "leaf": leaf,
        "plant": plant,
        "class": c.cls.astype(np.uint8),
    }


@pytest.fixture(scope="module")
def columns() -> dict[str, np.ndarray]:
    return _small_labelled()


def _cloud(cols: dict[str, np.ndarray], **fields: np.ndarray) -> Cloud:
    pts = np.column_stack([cols["x"], cols["y"], cols["z"]])
    return Cloud(pts, fields=fields)


# --- the integer columns ----------------------------------------------------------------------


def test_label_values_accept_integers_and_whole_floats(columns) -> None:
    leaf = columns["leaf"]
    whole = leaf.astype(np.float32)
    whole[::50] = np.nan  # CloudCompare: NaN is an unset scalar value
    c = _cloud(columns, a=leaf.astype(np.int16), b=whole, c=(leaf >= 0), frac=leaf + 0.25)
    np.testing.assert_array_equal(label_values(c, "a", stage="s", option="o"), leaf)
    got = label_values(c, "B", stage="s", option="o")  # case-insensitive when unambiguous
    expect = leaf.astype(np.int64)
    expect[::50] = -1
    np.testing.assert_array_equal(got, expect)
    assert integer_columns(c) == ["a", "b", "c"]


@pytest.mark.parametrize(
    ("fields", "name", "fragment"),
    [
        ({"label": np.arange(5)}, "leaf_id", "has no column 'leaf_id'; its integer columns are label; pass --labels"),
        ({"score": np.linspace(0, 1, 5)}, "leaf_id", "it has no integer column (columns besides x, y, z"),
        ({"score": np.linspace(0, 1, 5), "k": np.ones(5, int)}, "score", "holds non-integer values (e.g. 0.25)"),
        ({"big": np.array([0, 1, 2, 3, 2**40])}, "big", "outside the 32-bit integer range"),
        ({"inf": np.array([0, 1, np.inf, 3, 4.0])}, "inf", "holds infinite values"),
    ],
)
def test_label_values_errors_say_what_and_list_the_integer_columns(fields, name, fragment) -> None:
    c = Cloud(np.random.default_rng(0).random((5, 3)), fields=fields, source="scan.ply")
    with pytest.raises(StageError) as err:
        label_values(c, name, stage="segment.given_labels", option="--labels NAME")
    text = str(err.value)
    assert "\n" not in text and fragment in text and text.startswith("segment.given_labels: ")


def test_labelled_soil_plane_recovers_a_tilted_plane() -> None:
    rng = np.random.default_rng(1)
    n = np.array([0.3, -0.2, 0.9])
    n /= np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    uv = rng.uniform(-1, 1, (500, 2))
    soil = uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(0, 0.002, (500, 1)) * n + 2.0 * n
    normal, offset = labelled_soil_plane(soil, towards=[0, 0, 1])
    assert np.degrees(np.arccos(normal @ n)) < 0.5 and offset == pytest.approx(-2.0, abs=2e-3)
    flipped, off2 = labelled_soil_plane(soil, towards=[0, 0, -1])
    np.testing.assert_allclose(flipped, -normal)
    assert off2 == pytest.approx(-offset)
    with pytest.raises(ValueError, match="on a line"):
        labelled_soil_plane(np.outer(np.arange(10.0), [1, 2, 3]), towards=[0, 0, 1])
    with pytest.raises(ValueError, match="at least 3"):
        labelled_soil_plane(soil[:2], towards=[0, 0, 1])


# --- every reader carries the label columns ----------------------------------------------------

_PLY = {"f8": "double", "i4": "int", "i2": "short", "u2": "ushort", "u1": "uchar", "u4": "uint"}


def _ply(path: Path, cols: dict[str, np.ndarray], encoding: str) -> None:
    head = ["ply", f"format {encoding} 1.0", f"element vertex {len(cols['x'])}"]
    head += [f"property {_PLY[v.dtype.str[1:]]} {k}" for k, v in cols.items()]
    head.append("end_header")
    body: bytes
    if encoding == "ascii":
        rows = zip(*(v.tolist() for v in cols.values()))
        body = ("\n".join(" ".join(repr(x) for x in r) for r in rows) + "\n").encode()
    else:
        arr = np.empty(len(cols["x"]), dtype=[(k, "<" + v.dtype.str[1:]) for k, v in cols.items()])
        for k, v in cols.items():
            arr[k] = v
        body = arr.tobytes()
    path.write_bytes(("\n".join(head) + "\n").encode() + body)


def _write(fmt: str, path: Path, cols: dict[str, np.ndarray]) -> str:
    """Write ``cols`` as a foreign tool would; return the name the leaf column is read back under."""
    xyz = {k: cols[k] for k in "xyz"}
    leaf, plant, cls = cols["leaf"], cols["plant"], cols["class"]
    if fmt in ("ply-binary", "ply-ascii"):  # int, short and uchar properties
        enc = "binary_little_endian" if fmt == "ply-binary" else "ascii"
        _ply(path, {**xyz, "leaf_id": leaf, "plant_id": plant.astype(np.int16), "class": cls}, enc)
        return "leaf_id"
    if fmt == "ply-uint":  # unsigned: no negative, 0 is "no leaf" (not_leaf=[0])
        _ply(path, {**xyz, "organ": np.maximum(leaf, 0).astype(np.uint32), "plant_id": plant}, "binary_little_endian")
        return "organ"
    if fmt == "pcd":
        fields = {**xyz, "leaf_id": leaf, "plant_id": plant.astype(np.int16)}
        head = [
            "VERSION 0.7",
            "FIELDS " + " ".join(fields),
            "SIZE " + " ".join(str(v.dtype.itemsize) for v in fields.values()),
            "TYPE " + " ".join("F" if v.dtype.kind == "f" else "I" for v in fields.values()),
            "COUNT " + " ".join("1" for _ in fields),
            f"WIDTH {len(leaf)}",
            "HEIGHT 1",
            f"POINTS {len(leaf)}",
            "DATA binary",
        ]
        arr = np.empty(len(leaf), dtype=[(k, "<" + v.dtype.str[1:]) for k, v in fields.items()])
        for k, v in fields.items():
            arr[k] = v
        path.write_bytes(("\n".join(head) + "\n").encode() + arr.tobytes())
        return "leaf_id"
    if fmt in ("las", "laz"):
        header = laspy.LasHeader(point_format=1, version="1.4")
        header.scales = np.array([1e-6, 1e-6, 1e-6])
        header.offsets = np.zeros(3)
        header.add_extra_dims(
            [
                laspy.ExtraBytesParams(name="leaf_id", type=np.int32),
                laspy.ExtraBytesParams(name="plant_id", type=np.int16),
            ]
        )
        las = laspy.LasData(header)
        las.x, las.y, las.z = cols["x"], cols["y"], cols["z"]
        las.classification = np.where(cls == PointClass.GROUND, 2, 1).astype(np.uint8)  # ASPRS: 2 is ground
        las.leaf_id, las.plant_id = leaf, plant
        las.write(str(path))
        return "leaf_id"
    if fmt == "csv":  # a header line names the columns
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["x", "y", "z", "leaf_id", "plant_id"])
            w.writerows(zip(*(v.tolist() for v in (*xyz.values(), leaf, plant))))
        return "leaf_id"
    if fmt == "txt":  # Label3DMaize's layout: x y z label, no header, no negative labels (0: none here)
        np.savetxt(path, np.column_stack([*xyz.values(), np.maximum(leaf, 0)]), fmt=["%.17g"] * 3 + ["%d"])
        return "label"
    if fmt == "npz":
        np.savez(path, points=np.column_stack(list(xyz.values())), leaf_id=leaf, plant_id=plant)
        return "leaf_id"
    if fmt == "npy":  # one float array: the 4th column is col3, whole-valued floats
        np.save(path, np.column_stack([*xyz.values(), leaf.astype(float)]))
        return "col3"
    raise AssertionError(fmt)


UNSIGNED = ("ply-uint", "txt")  # formats written with 0 for "no leaf"
FORMATS = {
    "ply-binary": "ply",
    "ply-ascii": "ply",
    "ply-uint": "ply",
    "pcd": "pcd",
    "las": "las",
    "laz": "laz",
    "csv": "csv",
    "txt": "txt",
    "npz": "npz",
    "npy": "npy",
}


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_every_reader_carries_the_leaf_column(tmp_path: Path, columns, fmt: str) -> None:
    path = tmp_path / f"cloud.{FORMATS[fmt]}"
    name = _write(fmt, path, columns)
    cloud = read(path)
    assert name in integer_columns(cloud), (fmt, sorted(cloud.fields))
    got = label_values(cloud, name, stage="t", option="o")
    want = np.maximum(columns["leaf"], 0) if fmt in UNSIGNED else columns["leaf"]
    np.testing.assert_array_equal(got, want)
    if "plant_id" in cloud.fields:
        np.testing.assert_array_equal(label_values(cloud, "plant_id", stage="t", option="o"), columns["plant"])


@pytest.fixture(scope="module")
def reference(tmp_path_factory, columns) -> dict:
    """The measure flow on the binary PLY: the areas every other format must give."""
    d = tmp_path_factory.mktemp("ref")
    _write("ply-binary", d / "c.ply", columns)
    out = d / "out"
    assert main(["run", str(d / "c.ply"), "--flow", "measure", "--out", str(out)]) == 0
    return json.loads((out / "result.json").read_text())


@pytest.mark.parametrize("fmt", ["ply-ascii", "ply-uint", "pcd", "las", "csv", "txt", "npz", "npy"])
def test_every_format_measures_the_same_given_leaves(tmp_path: Path, columns, reference, fmt: str) -> None:
    path = tmp_path / f"cloud.{FORMATS[fmt]}"
    name = _write(fmt, path, columns)
    args = ["run", str(path), "--flow", "measure", "--labels", name, "--out", str(tmp_path / "o")]
    if fmt in UNSIGNED:
        args += ["--set", "segment.given_labels.not_leaf=[0]"]
    assert main(args) == 0
    got = json.loads((tmp_path / "o" / "result.json").read_text())
    want = {l["id"]: l["area_m2"] for l in reference["leaves"]}
    # the same points give the same areas; LAS holds them on its 1 µm grid, and area.leaf_surface is not
    # continuous in its points (docs/method.md, Leaf area: the margin blur's window): with the rng of
    # the stage id area.leaf_surface (area.som before the rename) the maize blade (leaf 1000) moves 0.6 %
    assert {l["id"]: l["area_m2"] for l in got["leaves"]} == pytest.approx(want, rel=1e-2 if fmt == "las" else 1e-6)


def test_given_ids_are_kept_in_every_output(tmp_path: Path, columns, reference) -> None:
    r = reference
    assert [l["id"] for l in r["leaves"]] == list(LEAF_IDS)
    assert [l["plant_id"] for l in r["leaves"]] == list(PLANT_IDS)
    assert [p["id"] for p in r["plants"]] == sorted(set(PLANT_IDS))
    assert [p["n_leaves"] for p in r["plants"]] == [2, 1]
    out = Path(r["input"]["path"]).parent / "out"
    rows = list(csv.DictReader((out / "leaves.csv").open()))
    assert [int(row["id"]) for row in rows] == list(LEAF_IDS)
    seg = read_ply(out / "segmented.ply")
    np.testing.assert_array_equal(seg.fields["leaf_id"], columns["leaf"])
    leafy = columns["leaf"] >= 0
    np.testing.assert_array_equal(seg.fields["class"][leafy], PointClass.LEAF)
    # no point is labelled ground (no class column was named): the base is the lowest points, +z assumed
    codes = {w["code"] for w in r["warnings"]}
    assert "no_ground" in codes and r["ground_plane"]["found"] is False
    for leaf in r["leaves"]:
        assert leaf["area_m2"] > 0 and leaf["length_m"] > 0 and leaf["inclination_deg"] is not None


def test_class_column_gives_the_soil_plane_and_ground_points(tmp_path: Path, columns) -> None:
    path = tmp_path / "c.las"
    _write("las", path, columns)
    out = tmp_path / "o"
    args = ["run", str(path), "--flow", "measure", "--out", str(out)]
    args += ["--set", "ground.given_labels.column=classification", "--set", "ground.given_labels.ground_values=[2]"]
    assert main(args) == 0
    r = json.loads((out / "result.json").read_text())
    assert r["ground_plane"]["found"] is True and "no_ground" not in {w["code"] for w in r["warnings"]}
    np.testing.assert_allclose(r["ground_plane"]["normal"], [0, 0, 1], atol=1e-6)
    assert r["point_classes"]["ground"] == int((columns["class"] == PointClass.GROUND).sum())
    top = [np.quantile(columns["z"][columns["plant"] == p], 0.999) for p in (5, 9)]  # the soil is z = 0
    assert [p["height_m"] for p in r["plants"]] == pytest.approx(top, abs=1e-3)


def test_no_plant_column_is_one_plant_and_says_so(tmp_path: Path, columns) -> None:
    cloud = _cloud(columns, leaf_id=columns["leaf"])
    r = laiflow.run(cloud, "measure", progress=False)
    assert [p["id"] for p in r.plants] == [0] and r.plants[0]["n_leaves"] == 3
    assert {l["plant_id"] for l in r.leaves} == {0}
    assert "one_plant" in {w["code"] for w in r.warnings}


def test_a_leaf_across_plants_goes_whole_to_its_majority(columns) -> None:
    plant = columns["plant"].copy()
    rows = np.flatnonzero(columns["leaf"] == LEAF_IDS[0])
    plant[rows[:100]] = 9  # a minority of leaf 7 is labelled plant 9
    plant[columns["leaf"] == LEAF_IDS[2]] = -1  # leaf 1000 has no plant
    r = laiflow.run(_cloud(columns, leaf_id=columns["leaf"], plant_id=plant), "measure", progress=False)
    owner = {l["id"]: l["plant_id"] for l in r.leaves}
    assert owner == {7: 5, 42: 5, 1000: -1}
    np.testing.assert_array_equal(r.cloud.plant_id[rows], 5)
    codes = {w["code"] for w in r.warnings}
    assert {"leaf_across_plants", "leaves_without_plant"} <= codes


def test_stem_and_not_leaf_values(columns) -> None:
    label = columns["leaf"].copy()
    label[label < 0] = 0  # 0: unlabelled (soil)
    label[label == LEAF_IDS[1]] = 1  # pretend leaf 42 is the stem
    cloud = _cloud(columns, label=label)
    r = laiflow.run(
        cloud,
        "measure",
        progress=False,
        labels="label",
        overrides=["segment.given_labels.not_leaf=[0]", "segment.given_labels.stem=[1]"],
    )
    assert [l["id"] for l in r.leaves] == [LEAF_IDS[0], LEAF_IDS[2]]
    np.testing.assert_array_equal(r.cloud.cls[label == 1], PointClass.STEM)
    np.testing.assert_array_equal(r.cloud.cls[label == 0], PointClass.UNASSIGNED)
    np.testing.assert_array_equal(r.cloud.plant_id[label == 1], 0)


def test_tiny_given_leaves_are_flagged_not_fatal(columns) -> None:
    leaf = columns["leaf"].copy()
    soil = np.flatnonzero(leaf < 0)
    leaf[soil[:3]] = 77  # a 3-point "leaf": no frame, no area, no traits
    r = laiflow.run(_cloud(columns, leaf_id=leaf), "measure", progress=False)
    tiny = next(l for l in r.leaves if l["id"] == 77)
    assert tiny["area_m2"] == 0 and tiny["length_m"] is None and "unmeasured" in tiny["flags"]
    assert len(r.leaves) == 4


# --- one-line errors --------------------------------------------------------------------------


def _err(capsys, args: list[str]) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("laiflow: error: "), err
    return err


def test_labels_missing_or_float_column_is_one_line_error(tmp_path: Path, capsys, columns) -> None:
    path = tmp_path / "c.ply"
    cols = {**{k: columns[k] for k in "xyz"}, "label": columns["leaf"], "score": columns["x"].copy()}
    _ply(path, cols, "binary_little_endian")
    out = ["--out", str(tmp_path / "o")]
    err = _err(capsys, ["run", str(path), "--flow", "measure", *out])
    assert "has no column 'leaf_id'; its integer columns are label; pass --labels NAME" in err
    err = _err(capsys, ["run", str(path), "--flow", "measure", "--labels", "score", *out])
    assert "column 'score'" in err and "non-integer values" in err and "integer columns are label" in err
    err = _err(capsys, ["run", str(path), "--labels", "label", *out])  # the paper flow reads no labels
    assert "--labels label" in err and "--flow measure" in err
    err = _err(capsys, ["run", str(path), "--flow", "measure", "--labels", "label", "--set",
                        "segment.given_labels.not_leaf=[" + ",".join(map(str, LEAF_IDS)) + "]", *out])  # fmt: skip
    assert "marks no point as a leaf" in err
    assert not (tmp_path / "o" / "result.json").exists()


def test_input_not_in_metres_without_a_scale_is_one_line_error(tmp_path: Path, capsys, columns) -> None:
    path = tmp_path / "mm.ply"
    mm = {**{k: columns[k] * 1000 for k in "xyz"}, "leaf_id": columns["leaf"]}
    _ply(path, mm, "binary_little_endian")
    err = _err(capsys, ["run", str(path), "--flow", "measure", "--out", str(tmp_path / "o")])
    assert "projected.occupancy_grid" in err and "pass --plant-height or --scale" in err


def test_labels_needs_a_flow_by_name(columns) -> None:
    from laiflow.flow.spec import load_flow

    with pytest.raises(UsageError, match="not a loaded Flow"):
        laiflow.run(_cloud(columns, leaf_id=columns["leaf"]), load_flow("measure"), labels="leaf_id")


# --- synthetic truth: area error without segmentation error ----------------------------------


@pytest.fixture(scope="module")
def truth_scene(tmp_path_factory):
    """exp1 seed 0 (one plant, tilted) at 0.4 density, written as PLY with its truth labels."""
    scene = make_scene(layout="exp1", seed=0, density=0.4)
    lab = scene.labels
    fields = {"leaf_id": lab["leaf_id"], "plant_id": lab["plant_id"], "class": lab["cls"].astype(np.uint8)}
    cloud = replace(scene.cloud, fields={**scene.cloud.fields, **fields})
    path = tmp_path_factory.mktemp("truth") / "scene.ply"
    laiflow.io.write(cloud, path, labels=False)
    return path, scene.truth


@pytest.mark.slow
@pytest.mark.parametrize("how", ["scale", "plant-height"])
def test_measure_truth_labelled_scene_matches_the_truth(tmp_path: Path, truth_scene, how: str) -> None:
    path, truth = truth_scene
    value = 1 / truth["scale_units_per_m"] if how == "scale" else truth["tallest_plant_height_m"]
    args = ["run", str(path), "--flow", "measure", f"--{how}", repr(value), "--out", str(tmp_path)]
    assert main([*args, "--set", "ground.given_labels.column=class"]) == 0
    r = json.loads((tmp_path / "result.json").read_text())
    true_area = {l["id"]: l["area_m2"] for l in truth["leaves"]}
    assert [l["id"] for l in r["leaves"]] == sorted(true_area)
    err = np.array([l["area_m2"] / true_area[l["id"]] - 1 for l in r["leaves"]])
    assert np.median(np.abs(err)) < 0.04 and np.abs(err).max() < 0.10, np.round(err, 3)
    assert r["leaf_area_m2"] / truth["total_leaf_area_m2"] - 1 == pytest.approx(0, abs=0.03)
    assert r["projected_leaf_area_m2"] / truth["projected_leaf_area_m2"] - 1 == pytest.approx(0, abs=0.04)
    assert r["plants"][0]["height_m"] == pytest.approx(truth["plants"][0]["height_m"], rel=0.03)
    # the soil is the plane of the points labelled ground: the scene's own up, not +z
    assert np.degrees(np.arccos(min(1.0, np.dot(r["ground_plane"]["normal"], truth["up"])))) < 2


@pytest.mark.slow
def test_measure_with_the_papers_som_shows_its_shrinkage_and_the_border_correction(truth_scene) -> None:
    """The measure flow with area.som in place of its estimator: the plain lattice misses a strip all round."""
    import yaml

    from laiflow.flow.spec import builtin_flows

    path, truth = truth_scene
    doc = yaml.safe_load(builtin_flows()["measure"].read_text(encoding="utf-8"))
    totals = {}
    for border in (False, True):
        stages = [{"type": "area.som", "border": border} if s["type"].startswith("area.") else s for s in doc["stages"]]
        r = laiflow.run(
            path,
            {**doc, "stages": stages},
            scale=1 / truth["scale_units_per_m"],
            progress=False,
            overrides=["ground.given_labels.column=class"],
        )
        assert [l["id"] for l in r.leaves] == sorted(l["id"] for l in truth["leaves"])
        totals[border] = r.leaf_area_m2 / truth["total_leaf_area_m2"] - 1
    assert -0.35 < totals[False] < -0.12, totals
    assert totals[True] == pytest.approx(0, abs=0.05), totals


# --- real hand-labelled clouds -----------------------------------------------------------------


@pytest.mark.shared
@pytest.mark.parametrize("name", ["handheld-scanner/v-3-1-l-r.txt", "multiview/xy-v6-4k_34857_r.txt"])
def test_label3dmaize_one_leaf_per_label(tmp_path: Path, shared_data: Path, name: str) -> None:
    path = shared_data / "label3dmaize" / name
    out = tmp_path / "o"
    args = ["run", str(path), "--flow", "measure", "--labels", "label", "--set", "segment.given_labels.stem=[1]"]
    # no height is known: any plausible one (the labels are checked, not the areas)
    assert main([*args, "--plant-height", "1", "--out", str(out)]) == 0
    r = json.loads((out / "result.json").read_text())
    labels = np.loadtxt(path, usecols=3).astype(int)
    assert [l["id"] for l in r["leaves"]] == sorted(set(labels.tolist()) - {1})
    assert [l["n_points"] for l in r["leaves"]] == [int((labels == i).sum()) for i in sorted(set(labels) - {1})]
    assert r["point_classes"]["stem"] == int((labels == 1).sum())
    assert all(l["area_m2"] > 0 for l in r["leaves"] if l["n_points"] >= 50)
