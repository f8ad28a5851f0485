"""``area.*`` stages: one-sided area of every leaf, and A_GL.

Several estimators can run side by side in one flow (distinct ``id``); each lands in
``result.json`` under ``estimators[<id>]`` and the first one (or the one with
``primary: true``) sets the per-leaf ``area_m2`` and the top-level ``leaf_area_m2``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Generator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Literal, TypeVar, cast

import numpy as np

from laiflow.errors import LaiflowError
from laiflow.flow.context import RunContext
from laiflow.flow.data import FlowData, Leaf
from laiflow.geometry._core.thinning import available_cores
from laiflow.geometry.area.kohonen import KOHONEN_DEFAULTS
from laiflow.stages.base import Stage, StageParams, param, warn_unmeasured

T = TypeVar("T")


#: Leaves are measured on this many threads (each leaf is independent and seeded by its own id,
#: so the answers do not depend on it); much of the per-leaf work (KD-tree queries, Qhull, numpy
#: kernels) releases the GIL (measured in docs/method.md, Leaf area).
LEAF_THREADS = 2


def _map_leaves(fn: Callable[[Leaf], T], leaves: list[Leaf], *, threaded: bool = True) -> Generator[T, None, None]:
    """``map(fn, leaves)`` in order, on :data:`LEAF_THREADS` threads when it pays."""
    threads = min(LEAF_THREADS, available_cores()) if threaded else 1
    if threads < 2 or len(leaves) < 8:
        yield from map(fn, leaves)
        return
    ex = ThreadPoolExecutor(threads, thread_name_prefix="laiflow-leaf")
    try:
        yield from ex.map(fn, leaves)
    except BaseException:
        # Ctrl-C, an error, or the consumer stopped: the leaves not started are dropped and
        # those under way are not waited for (a leaf may take seconds; its result is unused).
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown()


class AreaStage(Stage):
    """Shared bookkeeping of leaf-area estimators; subclasses implement ``estimate``."""

    requires = ("cloud", "scale", "leaves")
    provides = ("leaf_area",)
    #: ``estimate`` may run for several leaves at once on threads (False for plugins unless they say so).
    thread_safe = False

    class Params(StageParams):
        primary: bool | None = param(None, "make this estimator the flow's primary one (default: the first area stage)")

    params: Params

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        """Return (area in m2, lattice/mesh vertices in metres or None, diagnostics)."""
        raise NotImplementedError

    def run(self, data: FlowData, ctx: RunContext) -> FlowData:
        leaf_rows = data.leaf_rows()
        per_leaf: list[dict[str, Any]] = []
        primary = data.primary_area is None if self.params.primary is None else bool(self.params.primary)
        total = 0.0
        failed: list[str] = []
        leaves = list(data.leaves.values())

        def measure(leaf: Leaf) -> tuple[Leaf, float, np.ndarray | None, dict[str, Any], str | None]:
            pts = data.metric(leaf_rows(leaf.id))
            try:
                return (leaf, *self.estimate(pts, leaf, data, ctx), None)
            except LaiflowError as exc:
                # A degenerate leaf (too few points, too thin) must not sink the whole run.
                return leaf, 0.0, None, {"flags": ["unmeasured"]}, f"leaf {leaf.id} ({len(pts)} points): {exc}"

        # closed at once on Ctrl-C or an error, so that the leaf threads stop taking leaves
        with contextlib.closing(_map_leaves(measure, leaves, threaded=self.thread_safe)) as results:
            for leaf, area, mesh, diag, error in ctx.progress(results, total=len(leaves), what="leaves"):
                if error is not None:
                    failed.append(error)
                area = float(area)
                total += area
                per_leaf.append({"id": int(leaf.id), "area_m2": round(area, 7)})
                if primary:
                    leaf.area_m2 = area
                    leaf.lattice_m = mesh
                    leaf.lattice_cells = diag.get("cells")
                    for flag in diag.get("flags", []):
                        if flag not in leaf.flags:
                            leaf.flags.append(flag)
        warn_unmeasured(ctx, failed, "could not be measured and count as 0 m2")
        data.estimators[self.id] = {"stage": self.name, "leaf_area_m2": round(total, 7), "leaves": per_leaf}
        data.estimator_stages[self.id] = self
        if primary:
            data.primary_area = self.id
            data.metrics["leaf_area_m2"] = total
        return data


class Som(AreaStage):
    """The paper's SOM (Section III-C, Fig. 7/9): a Kohonen lattice trained on the leaf's points, area = triangle sum.

    "Each polygon is then broken down into two triangles by indexing its four vertices v in order
    1 -> 2 -> 3 (triangle a) and 3 -> 4 -> 1 (triangle b). The total area of the surface can be
    approximated by adding the areas of all the triangles." The paper gives no lattice size,
    initialisation or schedule ("its granularity is controlled at will by the user"): the
    defaults are our choice on the tune scenes (:data:`~laiflow.geometry.area.kohonen.KOHONEN_DEFAULTS`,
    docs/method.md). ``border`` (on) and ``unfold`` (off) correct the plain map's shrinkage and
    folding by moving its own nodes only, so the lattice stays the thing whose area is summed. The
    paper names neither, but its lattice reaches the leaf's border (Fig. 9) and it reports 2.8-7.6 %
    total error; a plain converged map's border nodes sit half a cell inside the outline (-19 to
    -24 % on the tune leaves), the ``border`` correction brings it to -2.3 to +0.7 % (docs/method.md,
    The paper's SOM). ``border=false`` is the plain map.
    """

    name = "area.som"
    #: 2.0: the paper's SOM itself (1.x was the estimator now named ``area.leaf_surface``); 2.1: ``border``
    #: on by default (the plain map is 19-24 % short on the tune leaves, its border nodes half a cell inside)
    version = "2.1"
    thread_safe = True
    summary = (
        "one-sided area of each leaf (A_GL, Section III-C): a Kohonen SOM lattice trained on the leaf's points, "
        "summed over the two triangles of every square"
    )

    class Params(AreaStage.Params):
        rows: int = param(KOHONEN_DEFAULTS["rows"], "lattice nodes along the leaf's first principal axis", ge=2, le=200)
        cols: int = param(KOHONEN_DEFAULTS["cols"], "lattice nodes across the leaf", ge=2, le=60)
        init: Literal["pca", "random"] = param("pca", "initial lattice: a flat grid on the principal axes, or points")
        mode: Literal["batch", "online"] = param(KOHONEN_DEFAULTS["mode"], "Kohonen's batch map or the online rule")
        epochs: int = param(KOHONEN_DEFAULTS["epochs"], "training passes over the leaf's points", ge=1, le=500)
        sigma_start: float | None = param(
            None, "initial Gaussian neighbourhood radius (default: half the larger lattice side)", unit="nodes", gt=0
        )
        sigma_end: float = param(
            KOHONEN_DEFAULTS["sigma_end"], "final Gaussian neighbourhood radius", unit="nodes", gt=0
        )
        lr_start: float = param(KOHONEN_DEFAULTS["lr_start"], "initial learning rate (online mode)", gt=0, le=1)
        lr_end: float = param(KOHONEN_DEFAULTS["lr_end"], "final learning rate (online mode)", gt=0, le=1)
        search: Literal["exact", "walk"] = param(
            KOHONEN_DEFAULTS["search"],
            "batch mode's best-matching nodes: the exact nearest node, or a walk on the lattice",
        )
        max_points: int = param(KOHONEN_DEFAULTS["max_points"], "train on a random subset of this many points", ge=3)
        border: bool = param(
            True, "correct shrinkage: move the border nodes to the data's border (false: the plain map, ~20 % short)"
        )
        unfold: bool = param(False, "correct folding: smooth flipped lattice squares away")

    params: Params

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        from laiflow.geometry.area.kohonen import kohonen_area

        p = self.params
        kw = p.model_dump(exclude={"primary"})
        res = kohonen_area(points, rng=ctx.rng(leaf.id), **kw)
        return res.area_m2, res.lattice, dict(res.diagnostics)


class LeafSurface(AreaStage):
    """laiflow's leaf area: the outline's width integrated over a fitted mid-surface (the SOM places its rows)."""

    name = "area.leaf_surface"
    #: 1.1 as ``area.som`` 1.1 (renamed: it is not the paper's SOM; ``area.som`` is); 1.2: the outline's
    #: width is brought to the blur-deconvolved band width (issue 27, docs/method.md); 1.3: the area of
    #: the surface's ruffles about the smooth mid-surface can be added (``ruffles``, off by default), and
    #: both are stage switches; 1.4: no deconvolution on a sampled mesh (its points carry no blur); 1.5
    #: measured sections turning past half a turn by their arc (``sections``); 1.6 withdraws that (its
    #: noise constant was chosen after seeing a perturbation level: docs/method.md), the output is 1.4's
    version = "1.6"
    thread_safe = True
    summary = (
        "one-sided area of each leaf: a lattice on the leaf's fitted smooth mid-surface, its side columns on the "
        "measured outline, its rows placed by a SOM along the midrib, summed over its triangles"
    )

    class Params(AreaStage.Params):
        rows: int | None = param(
            None, "lattice nodes along the leaf (default: from the leaf's aspect ratio)", ge=3, le=200
        )
        cols: int | None = param(
            None, "lattice nodes across the leaf (default: from the leaf's aspect ratio)", ge=3, le=60
        )
        iterations: int | None = param(None, "batch-SOM epochs (default: the geometry function's)", ge=1, le=500)
        fit_every_point: bool = param(
            True,
            "fit the leaf frame on every working-set point (false: the FIT_POINTS_PER_KNOT subset, faster)",
        )
        deblur: bool = param(
            True, "bring the outline's width to the blur-deconvolved band width (never on a sampled mesh)"
        )
        ruffles: bool = param(
            False, "add the area of the surface's ruffles about the smooth mid-surface (off: tune got worse)"
        )

    params: Params

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        from laiflow.geometry.area.som import leaf_surface_area

        p = self.params
        shape = (p.rows, p.cols) if p.rows and p.cols else None
        # a sampled mesh's points lie on its surface, inside its boundary: the relief the deconvolution
        # would read as depth blur is the surface's own, and no blur fattened the outline
        deblur = p.deblur and not data.cloud.meta.get("mesh")
        kw: dict[str, Any] = {"shape": shape, "rng": ctx.rng(leaf.id), "deblur": deblur, "ruffles": p.ruffles}
        if p.iterations:
            kw["iterations"] = p.iterations
        fit = leaf.fit(points, rng=kw.pop("rng"), every_point=p.fit_every_point)
        res = leaf_surface_area(points, fit=fit, **kw)
        return res.area_m2, res.lattice, dict(getattr(res, "diagnostics", {}) or {})


class Allometric(AreaStage):
    """The paper's manual ground-truth formula: L x W x k with k = 0.75."""

    name = "area.allometric"
    version = "1.0"
    thread_safe = True
    summary = "one-sided area of each leaf as L x W x k (k = 0.75) from its midrib length and max width"

    class Params(AreaStage.Params):
        k: float = param(0.75, "shape coefficient of maize leaves (the paper's, after its reference [30])", gt=0, le=1)

    params: Params

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        from laiflow.geometry.leaf.traits import allometric_area, leaf_traits

        t = leaf_traits(points, up=data.up_vector(), fit=leaf.fit(points))
        return cast(float, allometric_area(t.length_m, t.max_width_m, k=self.params.k)), None, {}


class FlattenedDelaunay(AreaStage):
    """Unroll the leaf along its midrib, alpha-shape triangulate in 2D, sum the 3D triangles."""

    name = "area.flattened_delaunay"
    #: 1.1: dense leaves are thinned by a hash in their own frame (pose-free), another subset than 1.0's
    version = "1.1"
    thread_safe = True
    summary = "one-sided area of each leaf: unrolled along its midrib, alpha-shape triangulated, summed in 3D"

    class Params(AreaStage.Params):
        alpha_spacing: float | None = param(
            None,
            "alpha-shape radius in multiples of the measured point spacing (default: the geometry function's)",
            unit="spacing",
            gt=0,
        )

    params: Params

    def estimate(
        self, points: np.ndarray, leaf: Leaf, data: FlowData, ctx: RunContext
    ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
        from laiflow.geometry.leaf.outline import flattened_area

        alpha = None if self.params.alpha_spacing is None else self.params.alpha_spacing * data.spacing_m
        res = flattened_area(points, alpha=alpha, fit=leaf.fit(points))
        return res.area_m2, None, {}
