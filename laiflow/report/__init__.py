"""``laiflow report``: executed notebooks, self-contained HTML pages and an index per batch of inputs.

>>> from laiflow.report import make_reports                      # doctest: +SKIP
>>> entries, index = make_reports(["a.ply", "b.ply"], "reports",  # doctest: +SKIP
...                               parameters={"plant_height": 1.2})
"""

from laiflow.report.display import figure, note
from laiflow.report.index import index_html, write_index
from laiflow.report.report import (
    ReportEntry,
    check_parameters,
    ensure_kernel,
    execute_notebook,
    make_reports,
    notebook_html,
    notebook_parameters,
    report_notebook,
    report_one,
)

__all__ = [
    "ReportEntry",
    "check_parameters",
    "ensure_kernel",
    "execute_notebook",
    "figure",
    "index_html",
    "make_reports",
    "note",
    "notebook_html",
    "notebook_parameters",
    "report_notebook",
    "report_one",
    "write_index",
]
