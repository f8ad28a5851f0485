"""The paper's experiments (Zermas et al. 2017, Fig. 8, Tables I and II) on synthetic scenes.

Used by ``notebooks/02_paper_experiments.ipynb``: each of the six layouts is generated
with exact truth, run through a flow with the known tallest-plant height (the paper's
Eq. 8 ruler), and laid out in the shape of Table I with the paper's numbers beside
laiflow's. The paper measured artificial V6 plants; laiflow's truth is a synthetic
scene, so the comparison is of *errors*, not of areas.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from laiflow.viz.tables import HtmlTable, cell_text, html_table

__all__ = ["PAPER_TABLE_I", "PAPER_TABLE_II", "ExperimentRow", "run_experiment", "table_i", "table_ii"]

logger = logging.getLogger(__name__)

#: Table I: per-plant estimates (m2), total T, ground truth GT, relative error, LAI.
PAPER_TABLE_I: dict[str, dict[str, Any]] = {
    "exp1": {"plants": [0.1198], "T": 0.1198, "GT": 0.1119, "error": 0.0659, "lai": 1.6954},
    "exp2": {"plants": [0.1062, 0.1241], "T": 0.2303, "GT": 0.2238, "error": 0.0282, "lai": 1.6667},
    "exp3": {"plants": [0.1205, 0.1137, 0.1251], "T": 0.3593, "GT": 0.3357, "error": 0.0657, "lai": 2.6882},
    "exp4": {"plants": [0.1392, 0.1361, 0.1103, 0.0989], "T": 0.4845, "GT": 0.4476, "error": 0.0762, "lai": 2.6994},
    "exp5": {
        "plants": [0.1328, 0.1294, 0.1405, 0.1002, 0.0975],
        "T": 0.6004,
        "GT": 0.5595,
        "error": 0.0681,
        "lai": 1.8296,
    },
    "exp6": {
        "plants": [0.1216, 0.1090, 0.1377, 0.1150, 0.1281, 0.1000],
        "T": 0.7114,
        "GT": 0.6714,
        "error": 0.0562,
        "lai": 2.7205,
    },
}
#: Table II: estimated and true areas (m2) of ten leaves of experiment 6.
PAPER_TABLE_II: dict[str, list[float]] = {
    "area": [0.0204, 0.0062, 0.0122, 0.0031, 0.0320, 0.0228, 0.0210, 0.0190, 0.0189, 0.0295],
    "gt": [0.0168, 0.0055, 0.0051, 0.0086, 0.0261, 0.0247, 0.0247, 0.0165, 0.0165, 0.0261],
}


@dataclass
class ExperimentRow:
    """One experiment: laiflow's numbers, the scene's truth and the comparison."""

    layout: str
    seed: int
    plant_areas: list[float]
    total_m2: float | None
    truth_total_m2: float
    lai: float | None
    truth_lai: float
    comparison: dict[str, Any] = field(repr=False)
    result: Any = field(repr=False)
    truth: tuple[dict[str, Any], dict[str, np.ndarray]] = field(repr=False)

    @property
    def error(self) -> float:
        return float(self.comparison["total_area_error"])


def run_experiment(
    layout: str,
    *,
    seed: int = 0,
    density: float = 1.0,
    flow: str | dict[str, Any] = "laiflow",
    **scene_kwargs: Any,
) -> ExperimentRow:
    """Generate ``layout`` (``exp1``..``exp6``), run ``flow`` with the true tallest height, compare.

    Parameters
    ----------
    layout : str
        A layout of :func:`laiflow.synth.make_scene`.
    seed : int
        Scene seed (and flow seed).
    density : float
        Point-density factor of the scene (1: ~190 k points for exp6).
    """
    from laiflow.api import run
    from laiflow.evaluate import compare_with_truth
    from laiflow.synth import make_scene

    scene = make_scene(layout=layout, seed=seed, density=density, **scene_kwargs)
    truth = scene.truth
    result = run(scene.cloud, flow, plant_height=float(truth["tallest_plant_height_m"]), seed=seed)
    cmp = compare_with_truth(result, truth, scene.labels)
    plants = sorted(result.plants, key=lambda p: p["id"])
    logger.info("%s seed %d: leaf area %s vs %s", layout, seed, result.leaf_area_m2, truth["total_leaf_area_m2"])
    return ExperimentRow(
        layout=layout,
        seed=seed,
        plant_areas=[p.get("leaf_area_m2") or 0.0 for p in plants],
        total_m2=result.leaf_area_m2,
        truth_total_m2=float(truth["total_leaf_area_m2"]),
        lai=result.lai,
        truth_lai=float(truth["lai_ratio"]),
        comparison=cmp,
        result=result,
        truth=(truth, scene.labels),
    )


def _pct(v: float | None) -> str:
    return cell_text(None if v is None else 100.0 * v, 2)


def table_i(rows: Sequence[ExperimentRow]) -> HtmlTable:
    """Table I in the paper's shape, one column per experiment, laiflow above the paper.

    Rows: per-plant leaf area, total T, truth GT, error = |T - GT| / GT, LAI and the
    scene's true LAI (the paper had no true projected area, hence no true LAI).
    """
    n = max(
        [len(r.plant_areas) for r in rows]
        + [len(PAPER_TABLE_I.get(r.layout, {}).get("plants", [])) for r in rows]
        + [1]
    )
    header = [""] + [f"{r.layout} (seed {r.seed})" for r in rows]
    body: list[list[str]] = []
    for k in range(n):
        body.append(
            [f"plant {chr(97 + k)}"] + [cell_text(r.plant_areas[k], 4) if k < len(r.plant_areas) else "–" for r in rows]
        )
    body.append(["T laiflow (m²)"] + [cell_text(r.total_m2, 4) for r in rows])
    body.append(["GT scene truth (m²)"] + [cell_text(r.truth_total_m2, 4) for r in rows])
    body.append(["error laiflow (%)"] + [_pct(r.error) for r in rows])
    body.append(["error paper (%)"] + [_pct(PAPER_TABLE_I.get(r.layout, {}).get("error")) for r in rows])
    body.append(["LAI laiflow"] + [cell_text(r.lai, 4) for r in rows])
    body.append(["LAI scene truth"] + [cell_text(r.truth_lai, 4) for r in rows])
    body.append(["LAI paper"] + [cell_text(PAPER_TABLE_I.get(r.layout, {}).get("lai"), 4) for r in rows])
    bold = {n + 2, n + 3}
    return html_table(
        header,
        body,
        text_columns=(0,),
        caption="Table I: leaf area per plant, total, error and LAI",
        row_classes=["flag" if i in bold else "" for i in range(len(body))],
    )


def table_ii(row: ExperimentRow, *, n_leaves: int = 10) -> HtmlTable:
    """Table II in the paper's shape: the ``n_leaves`` largest matched leaves, laiflow vs truth.

    The paper's ten leaves of experiment 6 are listed beside for their errors' scale.
    """
    matches = sorted(row.comparison["matches"], key=lambda m: -(m["true_area_m2"] or 0.0))[:n_leaves]
    body = []
    for k, m in enumerate(matches):
        pa = PAPER_TABLE_II["area"][k] if k < len(PAPER_TABLE_II["area"]) else None
        pg = PAPER_TABLE_II["gt"][k] if k < len(PAPER_TABLE_II["gt"]) else None
        perr = None if pa is None or pg is None else abs(pa - pg) / pg
        body.append(
            [
                cell_text(k + 1),
                cell_text(m["pred"]),
                cell_text(m["area_m2"], 4),
                cell_text(m["true_area_m2"], 4),
                _pct(m["error"]),
                cell_text(pa, 4),
                cell_text(pg, 4),
                _pct(perr),
            ]
        )
    header = [
        "#",
        "laiflow leaf",
        "area laiflow (m²)",
        "GT truth (m²)",
        "error (%)",
        "area paper (m²)",
        "GT paper (m²)",
        "error paper (%)",
    ]
    return html_table(header, body, caption=f"Table II: single leaves of {row.layout} (the largest true leaves found)")
