"""``laiflow report``: run the report notebook on each input with papermill, export HTML.

For every input the shipped notebook (``laiflow/notebooks/cloud_report.ipynb``) is
executed in a Jupyter kernel running *this* Python; the folder ``<out>/<name>/``
receives ``report.ipynb`` (executed), ``report.html`` (self-contained: images as
base64, code hidden) and the run's ``result.json``, ``leaves.csv``, ``plants.csv``,
``segmented.ply``. Every file is written atomically; a failed report leaves
``report.failed.ipynb`` (the notebook up to the failing cell) and the previous
``report.html`` untouched.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from laiflow.errors import LaiflowError, UsageError

__all__ = [
    "ReportEntry",
    "check_parameters",
    "ensure_kernel",
    "execute_notebook",
    "make_reports",
    "notebook_html",
    "notebook_parameters",
    "report_notebook",
    "report_one",
]

logger = logging.getLogger(__name__)

#: Seconds one notebook cell may run.
CELL_TIMEOUT_S = 900


@dataclass
class ReportEntry:
    """One input's report: where it went and its headline numbers (or its error)."""

    input: str
    name: str
    folder: Path
    html: Path | None = None
    notebook: Path | None = None
    numbers: dict[str, Any] = field(default_factory=dict)
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def report_notebook() -> Path:
    """Path of the report notebook shipped inside the package."""
    return Path(str(resources.files("laiflow") / "notebooks" / "cloud_report.ipynb"))


def notebook_parameters(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Names and defaults (as source text, e.g. ``'"paper"'``) of a notebook's ``parameters`` cell."""
    import papermill

    return {name: info.get("default") for name, info in papermill.inspect_notebook(str(path)).items()}


def check_parameters(path: str | os.PathLike[str], params: dict[str, Any]) -> None:
    """Raise :class:`UsageError` when ``params`` names a parameter the notebook lacks.

    papermill only warns about unknown parameters and runs on with the defaults:
    a typo would silently give a report of something else.
    """
    known = notebook_parameters(path)
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise UsageError(
            f"{Path(path).name} has no parameter {', '.join(unknown)}; its parameters are {', '.join(sorted(known))}"
        )


def _same_python(argv0: str) -> bool:
    if argv0 in {"python", "python3", f"python{sys.version_info[0]}.{sys.version_info[1]}"}:
        return True  # jupyter_client substitutes sys.executable for these
    try:
        return Path(argv0).resolve() == Path(sys.executable).resolve() or Path(argv0).samefile(sys.executable)
    except OSError:
        return False


def ensure_kernel(name: str = "python3") -> str:
    """A kernel name whose kernelspec runs this interpreter (``sys.executable``).

    ``python3`` is used when it resolves to this Python; otherwise (no such
    kernelspec, or a user-level one pointing at another Python) a ``laiflow-python3``
    kernelspec is installed into ``sys.prefix`` (the venv) and used.
    """
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    ksm = KernelSpecManager()
    for candidate in (name, "laiflow-python3"):
        try:
            spec = ksm.get_kernel_spec(candidate)
        except NoSuchKernel:
            continue
        if spec.argv and _same_python(spec.argv[0]):
            return candidate
    from ipykernel.kernelspec import install

    try:
        install(kernel_name="laiflow-python3", prefix=sys.prefix, display_name="Python 3 (laiflow)")
    except OSError:
        install(kernel_name="laiflow-python3", user=True, display_name="Python 3 (laiflow)")
    logger.info("installed the laiflow-python3 kernelspec for %s", sys.executable)
    return "laiflow-python3"


class _NoFrontEndComms(logging.Filter):
    """Drops nbclient's "No handler found for comm target ..." (papermill's logger).

    Libraries open comms to a front-end when imported in a kernel (``import open3d`` imports
    Dash, which opens a ``dash`` comm); a report has no front-end, so the notice says nothing
    about the report.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("No handler found for comm target")


@functools.cache
def _kernel_manager_class() -> type | None:
    """A kernel manager that talks to the kernel over Unix sockets in a private folder.

    Over localhost TCP (jupyter_client's default) the kernel's ports are open to any local
    user and ipykernel warns on every report that the traffic is unencrypted. Unix sockets
    in a ``0700`` temporary folder are reachable by this user only. None on Windows (no
    IPC transport): the default TCP manager.
    """
    if os.name == "nt":
        return None
    import shutil
    import tempfile

    from jupyter_client import AsyncKernelManager

    class IPCKernelManager(AsyncKernelManager):  # type: ignore[misc, valid-type]
        def __init__(self, **kwargs: Any) -> None:
            super().__init__(**kwargs)
            self._socket_dir = tempfile.mkdtemp(prefix="laiflow-kernel-")  # mode 0700
            self.transport = "ipc"
            self.ip = os.path.join(self._socket_dir, "k")

        async def _async_cleanup_resources(self, restart: bool = False) -> None:
            await super()._async_cleanup_resources(restart=restart)
            if not restart:
                shutil.rmtree(self._socket_dir, ignore_errors=True)

        cleanup_resources = _async_cleanup_resources

    return IPCKernelManager


def execute_notebook(
    notebook: str | os.PathLike[str],
    output: str | os.PathLike[str],
    parameters: dict[str, Any],
    *,
    label: str,
    cwd: str | os.PathLike[str] | None = None,
    kernel_name: str | None = None,
) -> Any:
    """Execute ``notebook`` with ``parameters`` into ``output`` atomically; return the executed node.

    Raises
    ------
    UsageError
        A parameter the notebook does not declare.
    LaiflowError
        A cell failed: one line naming ``label``, the cell and the exception; the
        partial notebook is kept as ``<output stem>.failed.ipynb``.
    """
    import papermill
    from papermill.exceptions import PapermillExecutionError

    check_parameters(notebook, parameters)
    output = Path(output)
    partial = output.with_name(f".{output.stem}.partial.ipynb")
    failed = output.with_name(f"{output.stem}.failed.ipynb")
    quiet = _NoFrontEndComms()
    logging.getLogger("papermill").addFilter(quiet)
    try:
        nb = papermill.execute_notebook(
            str(notebook),
            str(partial),
            parameters=parameters,
            kernel_name=kernel_name or ensure_kernel(),
            progress_bar=False,
            log_output=False,
            cwd=None if cwd is None else str(cwd),
            execution_timeout=CELL_TIMEOUT_S,
            **({"kernel_manager_class": km} if (km := _kernel_manager_class()) is not None else {}),
        )
    except PapermillExecutionError as exc:
        if partial.exists():
            os.replace(partial, failed)
        src = next((ln.strip() for ln in (exc.source or "").splitlines() if ln.strip() and not ln.startswith("#")), "")
        detail = (str(exc.evalue).strip().splitlines() or [""])[0]
        raise LaiflowError(
            f"report {label}: cell {exc.exec_count} ({src[:60]}) failed with {exc.ename}: {detail}; see {failed}"
        ) from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    finally:
        logging.getLogger("papermill").removeFilter(quiet)
    os.replace(partial, output)
    failed.unlink(missing_ok=True)
    return nb


def notebook_html(nb: Any) -> str:
    """Self-contained HTML of an executed notebook: outputs and text only, images inline."""
    from nbconvert import HTMLExporter

    exporter = HTMLExporter(template_name="lab")
    exporter.exclude_input = True
    exporter.exclude_input_prompt = True
    exporter.exclude_output_prompt = True
    exporter.embed_images = True
    exporter.mathjax_url = ""
    body, _ = exporter.from_notebook_node(_alt_images(nb))
    return _strip_remote_scripts(body)


def _alt_images(nb: Any) -> Any:
    """A copy of ``nb`` whose PNG outputs with alternative text are ``<img alt=...>`` HTML.

    nbconvert's lab template writes a PNG output's ``<img>`` without the ``alt`` kept in
    its metadata (then warns that it is missing); an HTML output keeps it.
    """
    import copy
    import html

    nb = copy.deepcopy(nb)
    for cell in nb.cells:
        for out in cell.get("outputs", []) if cell.cell_type == "code" else []:
            data = out.get("data", {})
            alt = out.get("metadata", {}).get("image/png", {}).get("alt")
            if "image/png" in data and alt and "text/html" not in data:
                src = "".join(data["image/png"]).replace("\n", "")
                data["text/html"] = f'<img src="data:image/png;base64,{src}" alt="{html.escape(alt)}">'
                del data["image/png"]
    return nb


def _strip_remote_scripts(body: str) -> str:
    """Drop ``<script src="http...">`` tags (MathJax, require.js): the page needs none."""
    import re

    return re.sub(r"<script[^>]*\bsrc=\"(?:https?:)?//[^\"]*\"[^>]*>\s*</script>", "", body)


def _numbers(result_json: Path) -> dict[str, Any]:
    d = json.loads(result_json.read_text(encoding="utf-8"))
    return {
        "leaf_area_m2": d.get("leaf_area_m2"),
        "projected_leaf_area_m2": d.get("projected_leaf_area_m2"),
        "lai": d.get("lai"),
        "paper_lai_ratio": d.get("paper_lai_ratio", d.get("lai")),
        "lai_ground": d.get("lai_ground"),
        "ground_area_source": d.get("ground_area_source"),
        "n_plants": d.get("n_plants"),
        "n_leaves": d.get("n_leaves"),
        "warnings": [f"{w.get('stage')}: {w.get('message')}" for w in d.get("warnings", [])],
    }


def report_one(
    input_path: str | os.PathLike[str],
    folder: str | os.PathLike[str],
    *,
    parameters: dict[str, Any] | None = None,
    notebook: str | os.PathLike[str] | None = None,
    kernel_name: str | None = None,
) -> ReportEntry:
    """Report one input into ``folder``: executed notebook, HTML and the run's results.

    Parameters
    ----------
    input_path : path
        The point cloud.
    folder : path
        Created if missing.
    parameters : dict, optional
        Notebook parameters besides ``input_path`` and ``out_dir`` (``flow``,
        ``plant_height``, ``scale``, ``overrides``, ...).
    """
    from laiflow.io.atomic import atomic_write_text

    src = Path(input_path)
    folder = Path(folder)
    entry = ReportEntry(input=str(src), name=folder.name, folder=folder)
    if not src.is_file():
        raise UsageError(f"report {src}: no such file; check the path")
    folder.mkdir(parents=True, exist_ok=True)
    nb_path = Path(notebook) if notebook else report_notebook()
    params = {"input_path": str(src.resolve()), "out_dir": str(folder.resolve()), **(parameters or {})}
    nb = execute_notebook(nb_path, folder / "report.ipynb", params, label=src.name, cwd=folder, kernel_name=kernel_name)
    atomic_write_text(folder / "report.html", notebook_html(nb))
    entry.html, entry.notebook = folder / "report.html", folder / "report.ipynb"
    if (folder / "result.json").is_file():
        entry.numbers = _numbers(folder / "result.json")
    return entry


def _names(inputs: Sequence[str | os.PathLike[str]]) -> list[str]:
    """Folder names from input stems, made unique (``plot``, ``plot-2``, ...)."""
    seen: dict[str, int] = {}
    out = []
    for p in inputs:
        stem = Path(p).name.split(".")[0] or "input"
        seen[stem] = seen.get(stem, 0) + 1
        out.append(stem if seen[stem] == 1 else f"{stem}-{seen[stem]}")
    return out


def make_reports(
    inputs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    parameters: dict[str, Any] | None = None,
    notebook: str | os.PathLike[str] | None = None,
    names: Sequence[str] | None = None,
    per_input: Sequence[dict[str, Any]] | None = None,
    progress: bool | None = None,
) -> tuple[list[ReportEntry], Path]:
    """Report every input into ``out/<name>/`` and write ``out/index.html``.

    ``names`` (output folder names) and ``per_input`` (parameters that differ per input,
    e.g. each plot's plant height from a heights CSV) are optional, one per input.
    ``progress`` draws a bar over the inputs (rate, ETA): True always, False never,
    None (default) on a terminal or in a notebook only (:mod:`laiflow.progress`).

    A failing input is recorded (its error shows in the index) and the others go on;
    a parameter the notebook lacks stops everything before any run.

    Returns
    -------
    (list of ReportEntry, Path of index.html)
    """
    from laiflow.progress import track
    from laiflow.report.index import write_index

    if not inputs:
        raise UsageError("laiflow report needs at least one input point cloud")
    nb_path = Path(notebook) if notebook else report_notebook()
    check_parameters(nb_path, {"input_path": "", "out_dir": "", **(parameters or {})})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    kernel = ensure_kernel()
    entries = []
    names = list(names) if names is not None else _names(inputs)
    extras = list(per_input) if per_input is not None else [{}] * len(inputs)
    for src, name, extra in track(list(zip(inputs, names, extras)), desc="report", unit="input", enabled=progress):
        folder = out / name
        try:
            entry = report_one(
                src, folder, parameters={**(parameters or {}), **extra}, notebook=nb_path, kernel_name=kernel
            )
        except LaiflowError as exc:
            logger.error("%s", exc)
            entry = ReportEntry(input=str(src), name=name, folder=folder, error=str(exc).splitlines()[0])
        entries.append(entry)
        logger.info("report %s: %s", name, "done" if entry.ok else entry.error)
    return entries, write_index(entries, out)
