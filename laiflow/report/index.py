"""``index.html``: one row per input of ``laiflow report`` with its headline numbers and link."""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

__all__ = ["index_html", "write_index"]

_CSS = (
    "body{font:14px/1.45 system-ui,sans-serif;margin:2em;color:#222}"
    "h1{font-size:1.5em}table{border-collapse:collapse}"
    "th,td{border:1px solid #ccc;padding:4px 10px;text-align:right;vertical-align:top}"
    "th{background:#eef3ee}td.t{text-align:left}tr.failed td{background:#fde8e8}"
    "ul{margin:0;padding-left:1.2em;text-align:left}.warn{color:#b35c00}.err{color:#a00}"
)


def _num(v: Any, nd: int) -> str:
    return "–" if v is None else f"{float(v):.{nd}f}"


def index_html(entries: Sequence[Any], *, base: str | os.PathLike[str], title: str = "laiflow reports") -> str:
    """The HTML text of the index. Links are relative to ``base`` (the index's folder).

    Parameters
    ----------
    entries : sequence of ReportEntry
    base : path
        Folder the index is written to.
    """
    base = Path(base)
    rows = []
    for e in entries:
        name = html.escape(e.name)
        if e.ok and e.html is not None:
            href = html.escape(Path(os.path.relpath(e.html, base)).as_posix(), quote=True)
            link = f'<a href="{href}">{name}</a>'
        else:
            link = name
        n = e.numbers
        warns = n.get("warnings") or []
        if e.ok:
            status = (
                f"<ul class='warn'>{''.join(f'<li>{html.escape(w)}</li>' for w in warns)}</ul>" if warns else "none"
            )
        else:
            status = f"<span class='err'>failed: {html.escape(e.error or '')}</span>"
        rows.append(
            f"<tr class='{'' if e.ok else 'failed'}'><td class='t'>{link}</td>"
            f"<td class='t'>{html.escape(str(e.input))}</td>"
            f"<td>{_num(n.get('leaf_area_m2'), 4)}</td><td>{_num(n.get('projected_leaf_area_m2'), 4)}</td>"
            f"<td>{_num(n.get('lai'), 3)}</td><td>{n.get('n_plants', '–')}</td><td>{n.get('n_leaves', '–')}</td>"
            f"<td class='t'>{status}</td></tr>"
        )
    n_ok = sum(1 for e in entries if e.ok)
    when = datetime.now(UTC).isoformat(timespec="seconds")
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
        f"<p>{n_ok} of {len(entries)} inputs reported ({when}). Click a name for its full report: the cloud by "
        "class, the leaves, skeleton and midribs, area lattices, the projected occupancy grid, per-plant and "
        "per-leaf numbers, and errors against the truth for synthetic scenes.</p>"
        "<table><tr><th>report</th><th>input</th><th>leaf area A_GL (m²)</th><th>projected A_PGL (m²)</th>"
        "<th>LAI</th><th>plants</th><th>leaves</th><th>warnings</th></tr>" + "".join(rows) + "</table></body></html>\n"
    )


def write_index(entries: Sequence[Any], out: str | os.PathLike[str]) -> Path:
    """Write ``out/index.html`` atomically and return its path."""
    from laiflow.io.atomic import atomic_write_text

    path = Path(out) / "index.html"
    atomic_write_text(path, index_html(entries, base=out))
    return path
