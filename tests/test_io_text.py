"""Delimited text point files (XYZ/TXT/CSV/PTS) and the CSV writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import laiflow.io as lio
from laiflow.cloud import Cloud
from laiflow.errors import InputError

LABEL3DMAIZE = Path(__file__).resolve().parents[2] / "shared" / "data" / "label3dmaize"


def assert_same_input(actual: np.ndarray, expected: np.ndarray) -> None:
    """Equal up to the one ulp that recentring (points - offset + offset) may cost."""
    np.testing.assert_allclose(actual, expected, rtol=0, atol=2 * np.spacing(np.abs(expected).max()))


def _rows(values: np.ndarray, sep: str, fmt: str = "{!r}") -> str:
    return "\n".join(sep.join(fmt.format(v.item()) for v in row) for row in values) + "\n"


@pytest.mark.parametrize("sep", [" ", ",", "\t", ";", "  \t "])
@pytest.mark.parametrize("header", [True, False])
@pytest.mark.parametrize("seed", [0, 1])
def test_xyz_label_any_separator(tmp_path: Path, sep: str, header: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 200))
    xyz = rng.normal(scale=10 ** rng.uniform(-2, 4), size=(n, 3))
    label = rng.integers(1, 15, n)
    table = np.column_stack([xyz, label])
    text = (sep.join(["x", "y", "z", "label"]) + "\n" if header else "") + _rows(table, sep)
    if sep == ";":
        text = text.replace(".", ",")  # European CSV: semicolons and decimal commas
    path = tmp_path / "plant.txt"
    path.write_text(text)
    cloud = lio.read(path)
    assert_same_input(cloud.input_points, xyz)
    np.testing.assert_array_equal(cloud.fields["label"], label)
    assert cloud.fields["label"].dtype.kind == "i"
    assert set(cloud.fields) == {"label"} and cloud.colors is None
    assert cloud.meta["format"] == "txt"


def test_headerless_float_fourth_column_is_col3(tmp_path: Path) -> None:
    path = tmp_path / "a.xyz"
    path.write_text("1 2 3 0.5\n4 5 6 1.5\n")
    cloud = lio.read(path)
    assert set(cloud.fields) == {"col3"}
    np.testing.assert_array_equal(cloud.fields["col3"], [0.5, 1.5])


# (file text, expected colours or None, expected normals or None, expected field names)
GUESSES = [
    ("1 2 3 255 0 128\n4 5 6 0 10 20\n", [[1, 0, 128 / 255], [0, 10 / 255, 20 / 255]], None, set()),
    ("1 2 3 0.5 0.25 0.125 9\n4 5 6 0.1 0.2 0.3 8\n", [[0.5, 0.25, 0.125], [0.1, 0.2, 0.3]], None, {"col6"}),
    ("1 2 3 0.6 0.8 0\n4 5 6 0 0.28 0.96\n", None, [[0.6, 0.8, 0], [0, 0.28, 0.96]], set()),
    ("1 2 3 0.6 0.8 0 10 20 30\n4 5 6 0 0.28 0.96 0 0 255\n", [[10 / 255, 20 / 255, 30 / 255], [0, 0, 1]],
     [[0.6, 0.8, 0], [0, 0.28, 0.96]], set()),
    ("1 2 3 -5 300 2\n4 5 6 7 8 9\n", None, None, {"label", "col4", "col5"}),
    ("1 2 3 -5.5 300 2\n4 5 6 7 8 9\n", None, None, {"col3", "col4", "col5"}),
    ("1 2 3 7 1000 2000 3000\n4 5 6 8 1 2 3\n", None, None, {"label", "col4", "col5", "col6"}),
]  # fmt: skip


@pytest.mark.parametrize(("text", "colours", "normals", "names"), GUESSES)
def test_headerless_column_guesses(tmp_path: Path, text: str, colours, normals, names: set[str]) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "g.txt"
    path.write_text(text)
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6]])
    if colours is None:
        assert cloud.colors is None
    else:
        np.testing.assert_allclose(cloud.colors, colours, atol=1e-7)
    if normals is None:
        assert cloud.normals is None
    else:
        np.testing.assert_allclose(cloud.normals, normals, atol=1e-7)
    assert set(cloud.fields) == names
    if colours is not None or normals is not None:
        assert any("add a header line to override" in note for note in cloud.meta["notes"])


@pytest.mark.parametrize(
    ("header", "scale"),
    [("x,y,z,r,g,b,intensity", 255), ("X,Y,Z,Red,Green,Blue,intensity", 255), ("x,y,z,red,green,blue,intensity", 1)],
)
def test_named_colour_columns(tmp_path: Path, header: str, scale: int) -> None:
    rng = np.random.default_rng(9)
    rgb = rng.integers(0, 256, (30, 3)) if scale == 255 else rng.random((30, 3))
    xyz = rng.normal(size=(30, 3))
    inten = rng.integers(0, 4000, 30)
    path = tmp_path / "c.csv"
    path.write_text(header + "\n" + _rows(np.column_stack([xyz, rgb, inten]), ","))
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points, xyz)
    np.testing.assert_allclose(cloud.colors, rgb / scale, atol=1e-7)
    np.testing.assert_array_equal(cloud.fields["intensity"], inten)


def test_comment_header_crlf_bom_and_pts_count(tmp_path: Path) -> None:
    path = tmp_path / "cc.txt"
    path.write_bytes(b"\xef\xbb\xbf//X,Y,Z,Nx,Ny,Nz\r\n1,2,3,0,0,1\r\n4,5,6,1,0,0\r\n")
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cloud.normals, [[0, 0, 1], [1, 0, 0]])
    path = tmp_path / "scan.pts"
    path.write_text("2\n1 2 3 -300 10 20 30\n4 5 6 1200 0 0 255\n")
    cloud = lio.read(path)
    np.testing.assert_array_equal(cloud.fields["intensity"], [-300, 1200])
    np.testing.assert_allclose(cloud.colors, [[10 / 255, 20 / 255, 30 / 255], [0, 0, 1]], atol=1e-7)
    path = tmp_path / "note.txt"
    path.write_text("# exported by SomeTool version 2\n1 2 3\n4 5 6\n")  # a comment, not a header
    np.testing.assert_array_equal(lio.read(path).points, [[1, 2, 3], [4, 5, 6]])


def test_text_nan_rows_dropped(tmp_path: Path) -> None:
    path = tmp_path / "n.xyz"
    path.write_text("1 2 3 1\nnan 2 3 2\n4 5 6 3\n7 inf 9 4\n")
    cloud = lio.read(path)
    assert cloud.meta["n_dropped_nonfinite"] == 2
    np.testing.assert_array_equal(cloud.fields["label"], [1, 3])
    np.testing.assert_array_equal(cloud.row_index, [0, 2])


CORRUPT_TEXT = [
    ("header only", b"x y z\n", "holds no rows of numbers"),
    ("only blanks", b"\n \n\t\n", "holds no rows of numbers"),
    ("stray text", b"1 2 3\n4 5 6\nend of file\n", "line 3: text row is not numbers"),
    ("ragged", b"1 2 3\n4 5 6 7\n8 9 10\n", "line 2: text row has 4 values, expected 3"),
    ("two columns", b"1 2\n3 4\n", "has 2 values; a point needs at least x, y, z"),
    ("header mismatch", b"x y z r\n1 2 3\n", "header names 4 columns but the rows hold 3"),
    ("binary", b"\x00\x01\x02\x03 1 2 3", "is binary, not a TXT text file"),
    ("non-utf8 header", b"x y \xff\xfe\n1 2 3\n", "header is not UTF-8"),
    ("empty comma field", b"1,2,3\n4,,6\n", "line 2: text row has 2 values"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "data", "fragment"), CORRUPT_TEXT, ids=[c[0] for c in CORRUPT_TEXT])
def test_corrupt_text(tmp_path: Path, case: str, data: bytes, fragment: str) -> None:
    path = tmp_path / "pts.txt"
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        lio.read(path)
    assert fragment in str(err.value)
    assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("labels", [True, False])
def test_write_csv_round_trip(tmp_path: Path, labels: bool) -> None:
    rng = np.random.default_rng(8)
    n = 120
    raw = rng.normal(size=(n, 3)) * 7 + [6.1e5, 5.3e6, 310.0]
    cloud = Cloud.from_input(raw, colors=rng.random((n, 3)), fields={"score": rng.random(n).astype(np.float32)})
    cloud.plant_id[:] = rng.integers(-1, 4, n)
    path = tmp_path / "out.csv"
    lio.write(cloud, path, labels=labels)
    assert path.read_text().splitlines()[0].startswith("x,y,z,red,green,blue,score")
    back = lio.read(path)
    assert_same_input(back.input_points, raw)
    # float32 is written with 9 significant digits: exact after casting back.
    np.testing.assert_array_equal(back.fields["score"].astype(np.float32), cloud.fields["score"])
    assert np.abs(back.colors - cloud.colors).max() <= 0.5 / 255 + 1e-6
    assert ("plant_id" in back.fields) is labels
    if labels:
        np.testing.assert_array_equal(back.fields["plant_id"], cloud.plant_id)


def test_label3dmaize_file() -> None:
    if not LABEL3DMAIZE.is_dir():
        pytest.skip(f"{LABEL3DMAIZE} is absent")
    path = sorted((LABEL3DMAIZE / "handheld-scanner").glob("*.txt"))[0]
    cloud = lio.read(path)
    lines = path.read_text().split("\n")
    first = [float(v) for v in lines[0].split()]
    assert len(cloud) == sum(1 for line in lines if line.strip())
    np.testing.assert_array_equal(cloud.input_points[0], first[:3])
    assert cloud.fields["label"][0] == int(first[3])
    assert set(cloud.fields) == {"label"}
    assert cloud.fields["label"].min() >= 1 and len(np.unique(cloud.fields["label"])) >= 3
