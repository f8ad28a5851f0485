"""area.poisson_mesh / area.ball_pivoting on analytic leaves with known area."""

from __future__ import annotations

import numpy as np
import pytest

from laiflow.cloud import Cloud, PointClass
from laiflow.flow.context import RunContext, RunOptions
from laiflow.flow.data import FlowData, Leaf
from laiflow.synth import primitives as P
from laiflow_poisson.mesh import ball_pivoting_sheet, poisson_sheet, triangle_areas
from laiflow_poisson.normals import inside_footprint, orient_normals, pca_normals
from laiflow_poisson.stages import BallPivoting, PoissonMesh

# (make, lo, hi): relative error bounds. Clean uniform samples: the sheet stops at the
# outermost samples, ~0.9 spacing short of the outline (README: -2 to -6 %).
CASES = {
    "flat": (lambda r: P.flat_strip(rng=r), -0.07, 0.0),
    "disc": (lambda r: P.disc(rng=r), -0.05, 0.0),
    "bent_over_pi": (lambda r: P.bent_strip(radius_m=0.1, rng=r), -0.07, 0.0),
    "folded": (lambda r: P.folded_strip(fold_deg=40.0, rng=r), -0.07, 0.0),
    "holed": (lambda r: P.holed_strip(rng=r), -0.07, 0.0),
    "maize": (lambda r: P.maize_blade(n_points=4000, rng=r), -0.07, 0.0),
    "thick_2mm": (lambda r: P.flat_strip(noise_normal_m=0.002, rng=r), -0.05, 0.04),
    "rays_3mm": (lambda r: P.maize_blade(noise_along_rays_m=0.003, n_points=4000, rng=r), -0.03, 0.08),
}


@pytest.mark.parametrize("case", list(CASES))
def test_poisson_sheet_area(case: str) -> None:
    make, lo, hi = CASES[case]
    seed = sum(map(ord, case)) % 97
    s = make(seed)
    res = poisson_sheet(s.points)
    err = res.area_m2 / s.area_m2 - 1
    assert lo <= err <= hi, f"{case}: {100 * err:+.1f} %"
    # the untrimmed closed shell is far off: the trimming is what makes the estimate
    assert res.untrimmed_area_m2 > 1.4 * s.area_m2
    assert triangle_areas(res.vertices, res.triangles).sum() == pytest.approx(res.area_m2)


def test_thick_leaf_is_measured_once_not_twice(monkeypatch: pytest.MonkeyPatch) -> None:
    """Consistent normals give one sheet through a thick leaf; the one-side test rescues bad ones."""
    import laiflow_poisson.mesh as mesh

    s = P.flat_strip(noise_normal_m=0.002, n_points=2000, rng=3)
    assert poisson_sheet(s.points).area_m2 / s.area_m2 == pytest.approx(1.0, abs=0.04)
    flips = np.where(np.random.default_rng(0).random(len(s.points)) < 0.5, -1.0, 1.0)[:, None]
    monkeypatch.setattr(mesh, "orient_normals", lambda n, i, reference=None: n * flips)
    both_faces = poisson_sheet(s.points, min_normal_cos=-1.0).area_m2 / s.area_m2
    one_side = poisson_sheet(s.points).area_m2 / s.area_m2
    assert both_faces > 1.8
    assert one_side < 1.1


def test_poisson_invariances() -> None:
    """Moving the leaf rigidly does not change the area; the input is never modified."""
    s = P.maize_blade(n_points=1500, rng=5)
    rot = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    pts = s.points @ rot.T + [10.0, -4.0, 2.0]
    before = pts.copy()
    a = poisson_sheet(s.points).area_m2
    b = poisson_sheet(pts).area_m2
    assert np.array_equal(pts, before)
    assert b == pytest.approx(a, rel=0.03)


def test_ball_pivoting_clean_leaf() -> None:
    s = P.flat_strip(rng=11)
    err = ball_pivoting_sheet(s.points).area_m2 / s.area_m2 - 1
    assert -0.08 < err < 0.0


def test_tiny_leaf_is_flagged_not_crashing() -> None:
    res = poisson_sheet(np.random.default_rng(0).normal(size=(5, 3)))
    assert res.area_m2 == 0.0 and "too_few_points" in res.diagnostics["flags"]


def test_orientation_is_consistent_on_a_bent_leaf() -> None:
    s = P.bent_strip(radius_m=0.08, n_points=2000, rng=2)  # bent by more than pi
    nrm, idx = pca_normals(s.points, k=16)
    out = orient_normals(nrm, idx)
    agree = np.einsum(
        "ij,ij->i",
        out[idx[:, 0]][:, None, :].repeat(idx.shape[1] - 1, 1).reshape(-1, 3),
        out[idx[:, 1:]].reshape(-1, 3),
    )
    assert (agree > 0).mean() > 0.995


def test_inside_footprint_on_a_square() -> None:
    g = np.stack(np.meshgrid(np.linspace(0, 1, 21), np.linspace(0, 1, 21)), -1).reshape(-1, 2)
    pts = np.column_stack([g, np.zeros(len(g))])
    q = np.array([[0.5, 0.5, 0.0], [0.52, 0.97, 0.0], [1.2, 0.5, 0.0], [0.5, -0.1, 0.0]])
    got = inside_footprint(q, np.tile([0.0, 0.0, 1.0], (4, 1)), pts, k=12)
    assert got.tolist() == [True, True, False, False]


def _two_leaf_data(seed: int) -> tuple[FlowData, list[float]]:
    a = P.flat_strip(length_m=0.3, width_m=0.06, n_points=1500, rng=seed)
    b = P.disc(radius_m=0.05, n_points=1200, rng=seed + 1)
    pts = np.concatenate([a.points, b.points + [0.0, 0.5, 0.3]])
    data = FlowData(cloud=Cloud(pts))
    data.cloud.cls[:] = PointClass.LEAF
    data.cloud.leaf_id[: len(a.points)] = 0
    data.cloud.leaf_id[len(a.points) :] = 1
    data.leaves = {0: Leaf(0, n_points=len(a.points)), 1: Leaf(1, n_points=len(b.points))}
    return data, [a.area_m2, b.area_m2]


@pytest.mark.parametrize("stage_cls, tol", [(PoissonMesh, 0.08), (BallPivoting, 0.12)])
def test_stage_writes_estimator_and_primary(stage_cls: type, tol: float) -> None:
    data, truth = _two_leaf_data(7)
    ctx = RunContext(options=RunOptions(seed=0), stage_id="mesh")
    out = stage_cls(id="mesh").run(data, ctx)
    est = out.estimators["mesh"]
    assert est["stage"] == stage_cls.name
    got = [leaf["area_m2"] for leaf in est["leaves"]]
    np.testing.assert_allclose(got, truth, rtol=tol)
    assert out.primary_area == "mesh"
    assert out.leaves[0].area_m2 == pytest.approx(got[0], rel=1e-5)
    assert out.leaves[0].lattice_m is not None and out.leaves[0].lattice_m.shape[1] == 3
