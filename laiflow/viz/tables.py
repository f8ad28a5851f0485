"""HTML tables of a run (no pandas): leaves with flags, headline numbers, errors against truth.

pandas is no dependency of laiflow: its Styler took 170-310x as long for a 60-leaf table
with flagged rows, after 0.5-0.7 s to import it (``benchmarks/library_choices.py``).

Each function returns an :class:`HtmlTable` (a ``str`` that notebooks display as
HTML) and writes it when ``save=`` is given.
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["TABLE_CSS", "HtmlTable", "cell_text", "html_table", "leaf_table", "summary_table", "truth_table"]

PathLike = str | os.PathLike[str]

TABLE_CSS = (
    "table.laiflow{border-collapse:collapse;font:13px/1.35 system-ui,sans-serif;margin:6px 0}"
    "table.laiflow th,table.laiflow td{border:1px solid #ccc;padding:3px 8px;text-align:right}"
    "table.laiflow th{background:#eef3ee;text-align:center}table.laiflow td.t{text-align:left}"
    "table.laiflow tr.flag td{background:#fff4e0}table.laiflow span.flag{color:#b35c00;font-weight:600}"
    "table.laiflow caption{text-align:left;font-weight:600;padding:4px 0}"
)


class HtmlTable(str):
    """An HTML fragment; Jupyter renders it through ``_repr_html_``."""

    def _repr_html_(self) -> str:
        return str(self)


def cell_text(v: Any, nd: int | None = None) -> str:
    """One escaped table cell: a dash for a missing or non-finite value, floats to ``nd`` decimals."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float) and nd is not None:
        return f"{v:.{nd}f}"
    return html.escape(str(v))


def html_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    caption: str | None = None,
    row_classes: Sequence[str] | None = None,
    text_columns: Sequence[int] = (),
    save: PathLike | None = None,
) -> HtmlTable:
    """A styled HTML table from already-escaped cell strings."""
    out = [f"<style>{TABLE_CSS}</style><table class='laiflow'>"]
    if caption:
        out.append(f"<caption>{html.escape(caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>")
    for i, row in enumerate(rows):
        cls = f" class='{row_classes[i]}'" if row_classes and row_classes[i] else ""
        tds = "".join(f"<td class='t'>{c}</td>" if j in text_columns else f"<td>{c}</td>" for j, c in enumerate(row))
        out.append(f"<tr{cls}>{tds}</tr>")
    out.append("</table>")
    table = HtmlTable("".join(out))
    if save is not None:
        from laiflow.io.atomic import atomic_write_text

        atomic_write_text(save, str(table))
    return table


def leaf_table(
    result: Any,
    *,
    truth: tuple[dict[str, Any], dict[str, np.ndarray]] | None = None,
    save: PathLike | None = None,
) -> HtmlTable:
    """One row per leaf: id, plant, area, length, width, inclination, points and flags.

    Flagged leaves are highlighted. With ``truth`` (from
    :func:`laiflow.synth.load_truth`), leaves are matched to true leaves by point IoU
    and the true area and relative error are added.
    """
    leaves = sorted(result.data.get("leaves", []), key=lambda l: l["id"])
    header = ["leaf", "plant", "area (cm²)", "length (cm)", "max width (cm)", "inclination (°)", "points", "flags"]
    match: dict[int, dict[str, Any]] = {}
    if truth is not None:
        from laiflow.evaluate import compare_with_truth

        cmp = compare_with_truth(result, truth[0], truth[1])
        match = {int(m["pred"]): m for m in cmp["matches"]}
        header += ["true leaf", "true area (cm²)", "error (%)"]
    rows, classes = [], []

    def cm(v: Any, f: float) -> Any:
        return None if v is None else float(v) * f

    for lf in leaves:
        flags = lf.get("flags") or []
        row = [
            cell_text(lf["id"]),
            cell_text(lf.get("plant_id")),
            cell_text(cm(lf.get("area_m2"), 1e4), 1),
            cell_text(cm(lf.get("length_m"), 100), 1),
            cell_text(cm(lf.get("max_width_m"), 100), 1),
            cell_text(lf.get("inclination_deg"), 1),
            cell_text(lf.get("n_points")),
            " ".join(f"<span class='flag'>{html.escape(f)}</span>" for f in flags) or "",
        ]
        if truth is not None:
            m = match.get(int(lf["id"]))
            row += (
                ["not matched", "–", "–"]
                if m is None
                else [cell_text(m["true"]), cell_text(cm(m["true_area_m2"], 1e4), 1), cell_text(cm(m["error"], 100), 1)]
            )
        rows.append(row)
        classes.append("flag" if flags else "")
    cap = f"{len(leaves)} leaves" + (f", {sum(1 for c in classes if c)} flagged" if any(classes) else "")
    return html_table(header, rows, caption=cap, row_classes=classes, text_columns=(7,), save=save)


def summary_table(result: Any, *, save: PathLike | None = None) -> HtmlTable:
    """Headline numbers: leaf area, projected area, LAI, plants, leaves, scale, warnings."""
    d = result.data
    rows = [
        ["total leaf area A_GL", cell_text(d.get("leaf_area_m2"), 4) + " m²"],
        ["projected leaf area A_PGL", cell_text(d.get("projected_leaf_area_m2"), 4) + " m²"],
        ["the paper's ratio A_GL / A_PGL (Eq. 1)", cell_text(d.get("paper_lai_ratio", d.get("lai")), 3)],
        [
            "LAI per ground area",
            cell_text(d.get("lai_ground"), 3)
            + (
                f" on {cell_text(d.get('ground_area_m2'), 4)} m² ({d.get('ground_area_source')})"
                if d.get("lai_ground")
                else ""
            ),
        ],
        ["rows", cell_text((d.get("rows") or {}).get("n_rows"))],
        ["plants", cell_text(d.get("n_plants"))],
        ["leaves", cell_text(d.get("n_leaves"))],
        ["scale", cell_text(d.get("scale_m_per_unit"), 6) + " m per unit — " + cell_text(d.get("scale_source"))],
        ["points", cell_text((d.get("input") or {}).get("n_points"))],
        ["warnings", cell_text(len(d.get("warnings", [])))],
    ]
    for w in d.get("warnings", []):
        rows.append(
            ["warning", f"<span class='flag'>{cell_text(w.get('stage'))}</span>: {cell_text(w.get('message'))}"]
        )
    return html_table(["quantity", "value"], rows, text_columns=(0, 1), save=save)


def truth_table(
    result: Any,
    truth: tuple[dict[str, Any], dict[str, np.ndarray]],
    *,
    save: PathLike | None = None,
) -> HtmlTable:
    """laiflow against the truth of a synthetic scene: values, truth and relative errors."""
    from laiflow.evaluate import compare_with_truth

    t, labels = truth
    c = compare_with_truth(result, t, labels)
    d = result.data
    true_scale = 1.0 / float(t["scale_units_per_m"]) if t.get("scale_units_per_m") else None

    def pct(v: float) -> str:
        return cell_text(None if v is None else 100 * v, 1)

    rows = [
        [
            "total leaf area (m²)",
            cell_text(d.get("leaf_area_m2"), 4),
            cell_text(t.get("total_leaf_area_m2"), 4),
            pct(c["total_area_error"]),
        ],
        [
            "projected leaf area (m²)",
            cell_text(d.get("projected_leaf_area_m2"), 4),
            cell_text(t.get("projected_leaf_area_m2"), 4),
            pct(c["projected_area_error"]),
        ],
        ["LAI", cell_text(d.get("lai"), 3), cell_text(t.get("lai_ratio"), 3), pct(c["lai_error"])],
        [
            "scale (m per unit)",
            cell_text(d.get("scale_m_per_unit"), 6),
            cell_text(true_scale, 6),
            pct(c["scale_error"]),
        ],
        ["plants", cell_text(d.get("n_plants")), cell_text(c["n_plants_true"]), "–"],
        [
            "leaves found (recall, IoU ≥ 0.5)",
            cell_text(len(c["matches"])),
            cell_text(c["instance_match"].n_true),
            pct(c["leaf_recall"]),
        ],
        ["leaf precision", cell_text(c["instance_match"].n_pred), "–", pct(c["leaf_precision"])],
        ["median per-leaf area error", "–", "–", pct(c["median_leaf_error"])],
    ]
    return html_table(
        ["quantity", "laiflow", "truth", "error or rate (%)"],
        rows,
        text_columns=(0,),
        caption="against the scene's exact truth",
        save=save,
    )
