"""The paper's SOM (``area.som``): a Kohonen lattice trained on the points, area = its triangle sum."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow import registry
from laiflow.errors import UsageError
from laiflow.flow.spec import load_flow
from laiflow.geometry.area.kohonen import KOHONEN_DEFAULTS, kohonen_area, kohonen_lattice, unfold_lattice
from laiflow.geometry.area.lattice import lattice_area
from laiflow.testing.fixtures import make_flow_data


def _strip(n: int = 2500, seed: int = 0, bend: float = 0.0) -> np.ndarray:
    """A 0.5 x 0.08 m strip (0.04 m2), optionally bent up along its length as z = bend x^2."""
    u = np.random.default_rng(seed).random((n, 2)) * [0.5, 0.08]
    return np.c_[u, bend * u[:, 0] ** 2]


def test_area_is_the_triangle_sum_of_the_returned_lattice() -> None:
    for kw in ({}, {"border": True}, {"border": True, "unfold": True}, {"mode": "online", "epochs": 5}):
        res = kohonen_area(_strip(), rows=12, cols=5, **kw)
        assert res.lattice.shape == (12, 5, 3)
        assert res.area_m2 == lattice_area(res.lattice)


def test_plain_som_shrinks_inside_the_outline_and_the_border_correction_undoes_it() -> None:
    pts = _strip()
    plain = kohonen_area(pts).area_m2
    fixed = kohonen_area(pts, border=True).area_m2
    # the plain lattice (40 x 7) loses about half a cell all round (1 of 6 cells across)
    assert 0.65 * 0.04 < plain < 0.82 * 0.04
    assert fixed == pytest.approx(0.04, rel=0.05)
    # and on a bent strip (arc length 0.5 m along x, so the same area to within 1 %)
    bent = kohonen_area(_strip(bend=0.4), border=True).area_m2
    assert bent == pytest.approx(0.0401, rel=0.05)


def test_online_mode_trains_a_lattice_over_the_points() -> None:
    pts = _strip(1500)
    w, bmu = kohonen_lattice(pts, rows=10, cols=4, mode="online", epochs=10, rng=1)
    assert w.shape == (10, 4, 3) and bmu.shape == (1500,)
    # every node is on the strip, and each wins points (no dead units on a uniform strip)
    assert w[..., 2].std() < 1e-9 and np.bincount(bmu, minlength=40).min() > 0
    plain = kohonen_area(pts, rows=20, cols=5, mode="online", epochs=10).area_m2
    fixed = kohonen_area(pts, rows=20, cols=5, mode="online", epochs=10, border=True).area_m2
    assert plain < 0.7 * 0.04 and fixed == pytest.approx(0.04, rel=0.08)


def test_walked_best_matching_nodes_give_about_the_exact_search_area() -> None:
    pts = _strip(bend=0.4)
    exact = kohonen_area(pts, border=True).area_m2
    assert kohonen_area(pts, border=True, search="walk").area_m2 == pytest.approx(exact, rel=0.01)


def test_seeded_training_is_reproducible() -> None:
    pts = _strip(800)
    for mode in ("batch", "online"):
        a = kohonen_area(pts, rows=8, cols=4, mode=mode, epochs=5, init="random", rng=3)
        b = kohonen_area(pts, rows=8, cols=4, mode=mode, epochs=5, init="random", rng=3)
        assert np.array_equal(a.lattice, b.lattice)


def test_unfold_removes_a_fold_and_moves_only_the_folded_nodes() -> None:
    x, y = np.meshgrid(np.arange(8.0), np.arange(6.0), indexing="ij")
    w = np.stack([x, y, np.zeros_like(x)], axis=-1)
    folded = w.copy()
    folded[4, :, 0] = 2.5  # row 4 pulled back past row 3: the squares either side of it flip
    out, left = unfold_lattice(folded)
    # the fold counts the doubled-back strip again (40 for the flat 7 x 5 = 35); unfolded, it does not
    assert lattice_area(folded) == pytest.approx(40.0) and left == 0
    assert lattice_area(out) == pytest.approx(35.0, rel=0.01)
    assert np.array_equal(out[:2], folded[:2]) and np.array_equal(out[-1], folded[-1])
    flat, left = unfold_lattice(w)
    assert left == 0 and np.array_equal(flat, w)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rows": 1}, "at least 2 x 2"),
        ({"init": "kmeans"}, "init must be"),
        ({"mode": "hybrid"}, "mode must be"),
        ({"search": "grid"}, "search must be"),
        ({"sigma_end": 0.0}, "must be positive"),
        ({"mode": "online", "lr_start": 0.01, "lr_end": 0.5}, "learning rates"),
    ],
)
def test_bad_parameters_are_one_line_usage_errors(kw: dict, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        kohonen_area(_strip(100), **kw)


def test_stage_is_the_paper_som_with_its_defaults_and_switches() -> None:
    cls = registry.get_stage("area.som")
    p = cls.Params()
    assert (p.rows, p.cols, p.mode, p.epochs) == (
        KOHONEN_DEFAULTS["rows"],
        KOHONEN_DEFAULTS["cols"],
        KOHONEN_DEFAULTS["mode"],
        KOHONEN_DEFAULTS["epochs"],
    )
    assert p.border is True and p.unfold is False  # the lattice reaches the leaf's border, as in the paper's Fig. 9
    fd = make_flow_data(("flat_strip", "disc"), n_points=800, rng=5)
    from laiflow.flow.context import RunContext

    data = fd.data
    stage = cls(cls.Params(rows=10, cols=4, border=True))
    out = stage.run(data, RunContext())
    for leaf in out.leaves.values():
        assert leaf.lattice_m is not None and leaf.lattice_m.shape == (10, 4, 3)
        assert leaf.area_m2 == pytest.approx(lattice_area(leaf.lattice_m))


def test_flows_name_their_estimator() -> None:
    def area_stages(name: str) -> list[tuple[str, dict]]:
        return [(s.type, s.params) for s in load_flow(name).stages if s.type.startswith("area.")]

    paper = area_stages("paper")
    assert [t for t, _ in paper] == ["area.som"]
    assert paper[0][1]["border"] is True and paper[0][1]["unfold"] is False
    assert [t for t, _ in area_stages("laiflow")] == ["area.leaf_surface"]
    assert load_flow().name == "laiflow"  # the default flow
    non_area = [[s.type for s in load_flow(n).stages if not s.type.startswith("area.")] for n in ("paper", "laiflow")]
    # the default flow adds only the whorl after the stems and the leaf-area intervals at the end (beyond the paper)
    beyond = [t for t in non_area[1] if t not in non_area[0]]
    assert beyond == ["plants.whorl", "uncertainty.split_half"] and non_area[1][-1] == "uncertainty.split_half"
    assert non_area[1][non_area[1].index("plants.whorl") - 1] == "plants.stems"
    assert [t for t in non_area[1] if t in non_area[0]] == non_area[0]
    large = [s.type for s in load_flow("paper-large").stages]
    assert large[0] == "voxel.downsample" and large[1:] == [s.type for s in load_flow("laiflow").stages]
