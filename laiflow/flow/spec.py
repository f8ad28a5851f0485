"""Flow files: YAML lists of typed stages, validated as a whole before any data is read.

```yaml
laiflow: 1
name: my-flow
description: the paper's stages, two area estimators side by side
stages:
  - type: ground.ransac_plane
    threshold_spacing: 3
  - {type: area.som, id: som}
  - {type: area.poisson_mesh, id: poisson, inputs: [skf]}
```

Every problem is collected and reported at once, each with its place
(``stages[2] (area.som).lattice: ...``) and did-you-mean hints.
"""

from __future__ import annotations

import difflib
import hashlib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from laiflow import registry
from laiflow.errors import FlowError, PluginError
from laiflow.stages.base import Stage

__all__ = ["DEFAULT_FLOW", "FLOW_KEYS", "Flow", "FlowStage", "builtin_flows", "load_flow", "parse_overrides"]

FLOW_KEYS = ("laiflow", "name", "description", "stages")
#: The built-in flow run when none is named: the paper's stages with laiflow's leaf area
#: (``area.leaf_surface``); ``paper`` runs the paper's own SOM (docs/method.md, Leaf area).
DEFAULT_FLOW = "laiflow"
STAGE_KEYS = ("type", "id", "inputs")
FORMAT_VERSION = 1


@dataclass
class FlowStage:
    """One validated stage of a flow."""

    index: int
    type: str
    id: str
    inputs: list[str]
    stage: Stage

    @property
    def params(self) -> dict[str, Any]:
        return self.stage.params.model_dump(mode="json")


@dataclass
class Flow:
    """A validated flow, ready to run."""

    name: str
    description: str
    stages: list[FlowStage]
    source: str
    sha256: str
    overrides: list[str] = field(default_factory=list)

    def provenance(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "source": self.source,
            "sha256": self.sha256,
            "overrides": list(self.overrides),
            "stages": [
                {
                    "id": s.id,
                    "type": s.type,
                    "version": type(s.stage).version,
                    "distribution": type(s.stage).distribution,
                    "params": s.params,
                }
                for s in self.stages
            ],
        }


def builtin_flows() -> dict[str, Path]:
    """Built-in flows shipped in ``laiflow/flows/*.yaml`` by name."""
    root = resources.files("laiflow") / "flows"
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith((".yaml", ".yml"))}


def _did_you_mean(word: str, options: list[str] | tuple[str, ...]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _read_flow_text(flow: str | Path) -> tuple[str, str]:
    """Return (text, source description) for a built-in name or a path."""
    flows = builtin_flows()
    if isinstance(flow, str) and flow in flows:
        return flows[flow].read_text(encoding="utf-8"), f"builtin:{flow}"
    path = Path(flow)
    if path.is_dir():
        raise FlowError(f"flow {str(flow)!r} is a directory; give a flow YAML file or a built-in name")
    if not path.exists():
        hint = _did_you_mean(str(flow), list(flows))
        raise FlowError(
            f"flow {str(flow)!r} is neither a built-in flow ({', '.join(sorted(flows))}) nor an existing file{hint}"
        )
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except UnicodeDecodeError:
        raise FlowError(f"{path}: not a UTF-8 text file; a flow is YAML text") from None
    except OSError as exc:
        raise FlowError(f"{path}: cannot read the flow: {exc.strerror or exc}") from None


def parse_overrides(items: list[str] | None) -> list[tuple[str, str, Any, str]]:
    """Parse ``--set target.param=value`` items into (target, param, value, raw)."""
    out = []
    for raw in items or []:
        if "=" not in raw:
            raise FlowError(f"--set {raw!r}: expected stage.param=value, e.g. --set area.som.rows=24")
        key, value_text = raw.split("=", 1)
        if "." not in key:
            raise FlowError(f"--set {raw!r}: expected stage.param=value, e.g. --set area.som.rows=24")
        target, name = key.rsplit(".", 1)
        try:
            value = yaml.safe_load(value_text) if value_text.strip() else None
        except yaml.YAMLError:
            value = value_text
        out.append((target.strip(), name.strip(), value, raw))
    return out


def _format_pydantic(where: str, exc: ValidationError, fields: list[str]) -> list[str]:
    problems = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "?"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = f"unknown parameter{_did_you_mean(str(err['loc'][0]), fields)}"
            if not msg.endswith("?"):
                msg += f" (known: {', '.join(fields)})"
        else:
            msg = f"{msg} (got {err.get('input')!r})"
        problems.append(f"{where}.{loc}: {msg}")
    return problems


def load_flow(flow: str | Path | dict[str, Any] = DEFAULT_FLOW, *, overrides: list[str] | None = None) -> Flow:
    """Load and validate a flow: a built-in name, a YAML path, or an already-parsed mapping.

    Raises
    ------
    FlowError
        With every problem found, each prefixed by its place.
    """
    if isinstance(flow, dict):
        text, source, doc = yaml.safe_dump(flow, sort_keys=False), "<dict>", flow
    else:
        text, source = _read_flow_text(flow)
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise FlowError(f"{source}: invalid YAML{where}: {problem}") from None
    sha = hashlib.sha256(text.encode()).hexdigest()
    problems: list[str] = []
    if not isinstance(doc, dict):
        raise FlowError(f"{source}: a flow is a YAML mapping with keys {', '.join(FLOW_KEYS)}")
    for key in doc:
        if key not in FLOW_KEYS:
            problems.append(f"{key}: unknown key{_did_you_mean(str(key), FLOW_KEYS)}")
    if doc.get("laiflow") != FORMAT_VERSION:
        problems.append(f"laiflow: must be {FORMAT_VERSION} (the flow format version), got {doc.get('laiflow')!r}")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        problems.append("name: required, a non-empty string")
    description = doc.get("description", "")
    if not isinstance(description, str):
        problems.append("description: must be a string")
    raw_stages = doc.get("stages")
    if not isinstance(raw_stages, list) or not raw_stages:
        problems.append("stages: required, a non-empty list of {type: family.name, ...}")
        raw_stages = []

    parsed_overrides = parse_overrides(overrides)
    used_overrides: set[int] = set()
    stages: list[FlowStage] = []
    seen_ids: set[str] = set()
    provided: set[str] = {"cloud"}
    for i, raw in enumerate(raw_stages):
        place = f"stages[{i}]"
        if not isinstance(raw, dict):
            problems.append(f"{place}: must be a mapping with a 'type' key, got {raw!r}")
            continue
        stype = raw.get("type")
        if not isinstance(stype, str):
            problems.append(f"{place}: missing 'type' (the stage name, e.g. ground.ransac_plane)")
            continue
        place = f"{place} ({stype})"
        sid = raw.get("id", stype)
        if not isinstance(sid, str) or not sid:
            problems.append(f"{place}.id: must be a non-empty string")
            sid = stype
        if sid in seen_ids:
            problems.append(f"{place}.id: {sid!r} is used twice; give side-by-side stages distinct ids")
        inputs = raw.get("inputs", [])
        if isinstance(inputs, str):
            inputs = [inputs]
        if not isinstance(inputs, list) or not all(isinstance(x, str) for x in inputs):
            problems.append(f"{place}.inputs: must be a list of earlier stage ids")
            inputs = []
        for ref in inputs:
            if ref not in seen_ids:
                problems.append(
                    f"{place}.inputs: {ref!r} is not the id of an earlier stage{_did_you_mean(ref, sorted(seen_ids))}"
                )
        seen_ids.add(sid)
        try:
            cls = registry.get_stage(stype)
        except PluginError as exc:
            problems.append(f"{place}: {exc}")
            continue
        values = {k: v for k, v in raw.items() if k not in STAGE_KEYS}
        for j, (target, pname, value, _raw) in enumerate(parsed_overrides):
            if target in (stype, sid):
                values[pname] = value
                used_overrides.add(j)
        fields = list(cls.Params.model_fields)
        try:
            params = cls.Params(**values)
        except ValidationError as exc:
            problems.extend(_format_pydantic(place, exc, fields))
            provided.update(cls.provides)  # later stages still get what it would provide: no knock-on problems
            continue
        missing = [r for r in cls.requires if r not in provided]
        if missing:
            problems.append(
                f"{place}: needs {', '.join(missing)} but no earlier stage provides "
                f"{'it' if len(missing) == 1 else 'them'}; put a stage that does before it"
            )
        provided.update(cls.provides)
        stages.append(FlowStage(i, stype, sid, list(inputs), cls(params, id=sid)))
    for j, (target, _pname, _v, raw) in enumerate(parsed_overrides):
        if j not in used_overrides:
            known = sorted({s.type for s in stages} | {s.id for s in stages})
            problems.append(f"--set {raw}: no stage {target!r} in this flow{_did_you_mean(target, known)}")
    if problems:
        label = name if isinstance(name, str) and name else source
        raise FlowError(f"flow {label!r} ({source}) is invalid: {len(problems)} problem(s)", problems)
    return Flow(str(name), str(description), stages, source, sha, list(overrides or []))
