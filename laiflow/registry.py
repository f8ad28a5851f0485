"""Stage discovery through the ``laiflow.stages`` entry-point group.

Built-in stages register in laiflow's own ``pyproject.toml`` exactly as third-party
plugins do. Discovery reads entry-point metadata only (nothing is imported) and is
cached; a stage class is imported the first time it is needed.

- A plugin that fails to import is a warning when listing, and a :class:`PluginError`
  carrying the original exception and naming the distribution when a flow uses it.
- Two distributions offering one name is a :class:`PluginError` naming both.
- An unknown name lists close matches, and for first-party plugins the pip command.
"""

from __future__ import annotations

import difflib
import logging
import warnings
from dataclasses import dataclass, field
from functools import cache, lru_cache
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from laiflow.errors import PluginError
from laiflow.stages.base import FAMILIES, NAME_PATTERN, PRODUCTS, Stage

log = logging.getLogger(__name__)

GROUP = "laiflow.stages"

#: Stages shipped as first-party plugin distributions under ``plugins/``.
KNOWN_PROVIDERS: dict[str, str] = {
    "area.poisson_mesh": "laiflow-poisson",
    "area.ball_pivoting": "laiflow-poisson",
    "ground.csf": "laiflow-csf",
}


@dataclass(frozen=True)
class StageEntry:
    """One ``laiflow.stages`` entry point, not yet imported."""

    name: str
    value: str
    distribution: str
    dist_version: str
    entry_point: EntryPoint = field(compare=False, repr=False)


@dataclass(frozen=True)
class StageInfo:
    """What ``laiflow stages`` lists for one stage."""

    name: str
    summary: str
    version: str
    distribution: str
    dist_version: str
    error: str | None = None


def _dist_of(ep: EntryPoint) -> tuple[str, str]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "<unknown>", "?"
    return dist.metadata["Name"] or "<unknown>", dist.version or "?"


@lru_cache(maxsize=1)
def _discover() -> tuple[dict[str, StageEntry], dict[str, tuple[StageEntry, ...]]]:
    found: dict[str, list[StageEntry]] = {}
    for ep in entry_points(group=GROUP):
        dist, ver = _dist_of(ep)
        entry = StageEntry(ep.name, ep.value, dist, ver, ep)
        bucket = found.setdefault(ep.name, [])
        # The same distribution seen twice on sys.path (e.g. editable + egg-info) is one offer.
        if not any(e.distribution == dist and e.value == ep.value for e in bucket):
            bucket.append(entry)
    entries = {n: v[0] for n, v in found.items() if len(v) == 1}
    conflicts = {n: tuple(v) for n, v in found.items() if len(v) > 1}
    return entries, conflicts


def refresh() -> None:
    """Forget cached discovery results (after installing or removing a plugin)."""
    _discover.cache_clear()
    _load.cache_clear()


def entries() -> dict[str, StageEntry]:
    """Every discovered stage entry by name (no imports)."""
    return dict(_discover()[0])


def conflicts() -> dict[str, tuple[StageEntry, ...]]:
    """Stage names offered by more than one distribution."""
    return dict(_discover()[1])


def available_names() -> list[str]:
    e, c = _discover()
    return sorted(set(e) | set(c))


def _conflict_error(name: str, offers: tuple[StageEntry, ...]) -> PluginError:
    who = " and ".join(f"{o.distribution} {o.dist_version} ({o.value})" for o in offers)
    return PluginError(f"stage '{name}' is offered by more than one distribution: {who}; uninstall one of them")


def unknown_stage_message(name: str) -> str:
    """The message for a stage name that is not installed, with hints."""
    msg = f"unknown stage type '{name}'"
    provider = KNOWN_PROVIDERS.get(name)
    if provider:
        return (
            f"{msg}: it is provided by the plugin distribution {provider}, which is not "
            f"installed; install it with: pip install {provider} "
            f"(from a laiflow checkout: pip install -e plugins/{provider})"
        )
    close = difflib.get_close_matches(name, available_names() + list(KNOWN_PROVIDERS), n=3)
    if close:
        return f"{msg}; did you mean {', '.join(repr(c) for c in close)}?"
    return f"{msg}; run 'laiflow stages' to list the installed ones"


@cache
def _load(name: str) -> type[Stage]:
    e, c = _discover()
    if name in c:
        raise _conflict_error(name, c[name])
    if name not in e:
        raise PluginError(unknown_stage_message(name))
    entry = e[name]
    try:
        obj: Any = entry.entry_point.load()
    except Exception as exc:
        raise PluginError(
            f"stage '{name}' from distribution {entry.distribution} {entry.dist_version} "
            f"failed to import ({entry.value}): {type(exc).__name__}: {exc}"
        ) from exc
    problem = _contract_problem(name, obj)
    if problem:
        raise PluginError(
            f"stage '{name}' from distribution {entry.distribution} does not follow the stage contract: {problem}"
        )
    obj.distribution = entry.distribution
    return obj  # type: ignore[no-any-return]


def _contract_problem(name: str, obj: Any) -> str | None:
    if not (isinstance(obj, type) and issubclass(obj, Stage)):
        return f"{obj!r} is not a subclass of laiflow.stages.base.Stage"
    if obj.name != name:
        return f"the class says name={obj.name!r} but its entry point is named {name!r}"
    m = NAME_PATTERN.match(name)
    if not m or m.group(1) not in FAMILIES:
        return f"name must be 'family.name' with family one of {', '.join(FAMILIES)}"
    for p in (*obj.requires, *obj.provides):
        if p not in PRODUCTS:
            return f"unknown product {p!r} in requires/provides"
    return None


def get_stage(name: str) -> type[Stage]:
    """Import and return the stage class registered under ``name``.

    Raises
    ------
    PluginError
        Unknown name (with hints), a name offered twice, an import failure (with the
        original exception chained), or a class that breaks the stage contract.
    """
    return _load(name)


def list_stages() -> list[StageInfo]:
    """Every installed stage with summary and version; broken plugins are warned about."""
    out: list[StageInfo] = []
    e, c = _discover()
    for name in sorted(set(e) | set(c)):
        if name in c:
            err = str(_conflict_error(name, c[name]))
            warnings.warn(err, stacklevel=2)
            first = c[name][0]
            out.append(StageInfo(name, "", "", first.distribution, first.dist_version, err))
            continue
        entry = e[name]
        try:
            cls = get_stage(name)
        except PluginError as exc:
            warnings.warn(str(exc), stacklevel=2)
            out.append(StageInfo(name, "", "", entry.distribution, entry.dist_version, str(exc)))
            continue
        out.append(StageInfo(name, cls.summary, cls.version, entry.distribution, entry.dist_version))
    return out
