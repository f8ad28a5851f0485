"""Leaf-area estimators side by side on the same leaves (``notebooks/03_compare_estimators``).

The built-in ``compare-area`` flow runs the leaf surface, the paper's SOM (plain and
corrected), flattened Delaunay, allometric and the Poisson mesh of the ``laiflow-poisson``
plugin after one segmentation; when the plugin
is not installed its stage is dropped (:func:`compare_area_flow`) and the Poisson
column is absent.
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np

from laiflow.viz.tables import HtmlTable, cell_text, html_table

__all__ = ["compare_area_flow", "estimator_errors", "estimator_summary", "estimator_table"]


def _installed(stage: str) -> bool:
    from laiflow import registry
    from laiflow.errors import PluginError

    try:
        registry.get_stage(stage)
    except PluginError:
        return False
    return True


def compare_area_flow() -> dict[str, Any]:
    """The ``compare-area`` flow as a mapping, without stages whose plugin is missing."""
    import yaml

    from laiflow.flow.spec import builtin_flows

    doc = yaml.safe_load(builtin_flows()["compare-area"].read_text(encoding="utf-8"))
    doc["stages"] = [s for s in doc["stages"] if _installed(s["type"] if isinstance(s, dict) else str(s))]
    return doc


def estimator_errors(result: Any, truth: tuple[dict[str, Any], dict[str, np.ndarray]] | None = None) -> dict[str, Any]:
    """Per-leaf areas of every estimator, with the true area of matched leaves.

    Returns
    -------
    dict
        ``estimators`` (ids in flow order), ``rows`` (one per leaf: ``id``, ``true``
        area or None, and ``areas`` {estimator: m2 or None}).
    """
    est = result.data.get("estimators") or {}
    names = list(est)
    per = {n: {int(l["id"]): l.get("area_m2") for l in est[n].get("leaves", [])} for n in names}
    true: dict[int, float] = {}
    if truth is not None:
        from laiflow.evaluate import compare_with_truth

        cmp = compare_with_truth(result, truth[0], truth[1])
        true = {int(m["pred"]): m["true_area_m2"] for m in cmp["matches"]}
    ids = sorted({i for d in per.values() for i in d})
    rows = [{"id": i, "true": true.get(i), "areas": {n: per[n].get(i) for n in names}} for i in ids]
    return {"estimators": names, "rows": rows, "totals": {n: est[n].get("leaf_area_m2") for n in names}}


def estimator_table(result: Any, truth: tuple[dict[str, Any], dict[str, np.ndarray]] | None = None) -> HtmlTable:
    """One row per leaf, one column per estimator (cm²), and the truth when given."""
    e = estimator_errors(result, truth)
    header = ["leaf"] + ([] if truth is None else ["truth (cm²)"]) + [f"{n} (cm²)" for n in e["estimators"]]
    body = []
    for r in e["rows"]:
        cells = [cell_text(r["id"])]
        if truth is not None:
            cells.append(cell_text(None if r["true"] is None else r["true"] * 1e4, 1))
        cells += [cell_text(None if r["areas"][n] is None else r["areas"][n] * 1e4, 1) for n in e["estimators"]]
        body.append(cells)
    return html_table(header, body, caption="leaf area per leaf and estimator")


def estimator_summary(result: Any, truth: tuple[dict[str, Any], dict[str, np.ndarray]] | None = None) -> HtmlTable:
    """Per estimator: total area, and against the truth the median and 90th-percentile |error|."""
    e = estimator_errors(result, truth)
    t_total = None if truth is None else truth[0].get("total_leaf_area_m2")
    body = []
    for n in e["estimators"]:
        errs = np.array(
            [abs(r["areas"][n] - r["true"]) / r["true"] for r in e["rows"] if r["true"] and r["areas"][n] is not None]
        )
        total = e["totals"].get(n)
        tot_err = None if (t_total is None or total is None) else abs(total - t_total) / t_total
        med = float(np.median(errs)) * 100 if len(errs) else math.nan
        p90 = float(np.quantile(errs, 0.9)) * 100 if len(errs) else math.nan
        body.append(
            [
                html.escape(n),
                cell_text(total, 4),
                cell_text(None if tot_err is None else 100 * tot_err, 1),
                cell_text(med, 1),
                cell_text(p90, 1),
                cell_text(len(errs)),
            ]
        )
    header = [
        "estimator",
        "total (m²)",
        "total error (%)",
        "median leaf error (%)",
        "90 % leaf error (%)",
        "leaves compared",
    ]
    return html_table(
        header, body, text_columns=(0,), caption="estimators against the truth" if truth else "estimators"
    )
