"""Agents by name, resolved the way Gymnasium resolves env ids.

The library evaluates any object with stable-baselines3's ``predict`` but never imports
the packages that define agents (``baselines``, ``agents``): it holds *entry-point
strings* (``"baselines.otd:OTD"``) and imports them on demand, as Gymnasium's registry
holds ``entry_point="module:Class"`` for envs it does not import.

The packages built on the library fill the registry through Python entry points declared
in their distribution's metadata (``pyproject.toml``)::

    [project.entry-points."otd_gym.agents"]
    otd = "baselines.otd:OTD"

    [project.entry-points."otd_gym.policy_loaders"]
    zip = "agents.policy:load_policy"

and anyone may add more at run time with :func:`register_agent` /
:func:`register_policy_loader`. An agent entry point is called as ``factory(env,
**agent_kwargs)``; a policy loader as ``loader(path, env, **agent_kwargs)`` for a path
with its suffix (``model.zip``) or a run directory holding ``model.zip``.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

AGENT_GROUP = "otd_gym.agents"
LOADER_GROUP = "otd_gym.policy_loaders"


class AgentError(ValueError):
    """An unknown agent name, a bad agent keyword, or a model that cannot be loaded."""


@dataclass(frozen=True)
class AgentSpec:
    """One registered agent: its name and the ``"module:attr"`` that builds it."""

    name: str
    entry_point: str

    def load(self) -> Callable[..., Any]:
        """Import the entry point (only now) and return the callable it names."""
        return _import(self.entry_point, f"agent {self.name!r}")


_AGENTS: dict[str, AgentSpec] = {}
_LOADERS: dict[str, str] = {}  # file suffix without the dot -> entry point
_PLUGINS_LOADED = False


def _check_entry_point(entry_point: str, what: str) -> str:
    if not isinstance(entry_point, str) or entry_point.count(":") != 1 or not all(entry_point.split(":")):
        raise AgentError(f"{what}: entry_point = {entry_point!r}; allowed: a string 'module.path:attr'")
    return entry_point


def _import(entry_point: str, what: str) -> Callable[..., Any]:
    mod_name, attr = entry_point.split(":")
    try:
        obj: Any = importlib.import_module(mod_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise AgentError(f"{what}: cannot import {entry_point!r} ({type(exc).__name__}: {exc})") from exc
    return obj


def register_agent(name: str, entry_point: str, *, override: bool = False) -> AgentSpec:
    """Register ``name`` (case-insensitive) for ``entry_point`` (``"module:attr"``).

    Registering the same name for the same entry point again is harmless; another entry
    point for a registered name needs ``override=True``."""
    if not isinstance(name, str) or not name.strip() or any(c.isspace() for c in name):
        raise AgentError(f"agent name = {name!r}; allowed: a non-empty string without spaces")
    key = name.lower()
    _check_entry_point(entry_point, f"agent {name!r}")
    old = _AGENTS.get(key)
    if old is not None and old.entry_point != entry_point and not override:
        raise AgentError(f"agent {name!r} is already registered as {old.entry_point!r}; "
                         "pass override=True to replace it")
    spec = AgentSpec(key, entry_point)
    _AGENTS[key] = spec
    return spec


def register_policy_loader(suffix: str, entry_point: str, *, override: bool = False) -> None:
    """Register the loader of trained policies stored in files ending ``.suffix``."""
    key = suffix.lower().lstrip(".")
    _check_entry_point(entry_point, f"policy loader {suffix!r}")
    old = _LOADERS.get(key)
    if old is not None and old != entry_point and not override:
        raise AgentError(f"policy loader for .{key} is already {old!r}; pass override=True to replace it")
    _LOADERS[key] = entry_point


def _load_plugins() -> None:
    """Read the entry points of the installed distributions once (no module imported)."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for ep in entry_points(group=AGENT_GROUP):
        if ep.name.lower() not in _AGENTS:
            register_agent(ep.name, ep.value)
    for ep in entry_points(group=LOADER_GROUP):
        if ep.name.lower() not in _LOADERS:
            register_policy_loader(ep.name, ep.value)


def registered_agents() -> dict[str, AgentSpec]:
    """Every registered agent by name (sorted)."""
    _load_plugins()
    return dict(sorted(_AGENTS.items()))


def allowed_agents() -> str:
    """The allowed agent names and model files, for error messages."""
    _load_plugins()
    names = ", ".join(sorted(_AGENTS)) or "(none registered)"
    files = "/".join(f".{s}" for s in sorted(_LOADERS)) or "(no policy loader registered)"
    return f"{names}, or the path of a trained model ({files} file or its run directory)"


def _check_kwargs(factory: Callable[..., Any], kwargs: Mapping[str, Any], what: str, skip: int) -> None:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return
    params = list(sig.parameters.values())[skip:]
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return
    allowed = [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise AgentError(f"{what}: unknown keyword{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                         f"allowed: {', '.join(allowed) if allowed else 'none'}")


def _zoo_model(path: Path) -> Path | None:
    """The model of an RL Zoo log folder (``ENV.zip`` beside ``ENV/config.yml``), given the
    log folder or its ``ENV/`` folder; ``None`` if ``path`` is none."""
    if (path / "config.yml").is_file():
        cands = [path.parent / f"{path.name}.{s}" for s in sorted(_LOADERS)]
    else:
        cands = [path / f"{d.name}.{s}" for d in sorted(path.iterdir()) if (d / "config.yml").is_file()
                 for s in sorted(_LOADERS)]
    found = [c for c in cands if c.is_file()]
    return found[0] if len(found) == 1 else None


def _model_path(path: Path) -> Path | None:
    """The policy file for ``path``: a file with a registered suffix, a run directory
    holding ``model.<suffix>``, or a path given without its suffix (SB3 style)."""
    if path.is_dir():
        for suffix in sorted(_LOADERS):
            if (path / f"model.{suffix}").is_file():
                return path / f"model.{suffix}"
        return _zoo_model(path)
    if path.suffix.lower().lstrip(".") in _LOADERS:
        return path
    for suffix in sorted(_LOADERS):
        cand = path.with_name(f"{path.name}.{suffix}")
        if cand.is_file():
            return cand
    return None


def resolves(name_or_path: Any) -> bool:
    """Whether :func:`make_agent` would find this agent: a registered name, or the path of
    a policy file a registered loader reads (checked without importing anything)."""
    _load_plugins()
    key = str(name_or_path)
    if key.lower() in _AGENTS:
        return True
    model = _model_path(Path(key))
    return model is not None and model.is_file()


def make_agent(name_or_path: Any, env: Any, **agent_kwargs: Any) -> Any:
    """The agent for a registered name or a trained model's path, acting on ``env``.

    ``agent_kwargs`` go to the agent's factory (``--agent-kwargs`` on the command line);
    an unknown keyword, an unknown name or a missing model raises :class:`AgentError`
    naming what is allowed. Bad values are the factory's own ``ValueError``."""
    _load_plugins()
    key = str(name_or_path)
    spec = _AGENTS.get(key.lower())
    if spec is not None:
        factory = spec.load()
        _check_kwargs(factory, agent_kwargs, f"agent {spec.name!r}", skip=1)
        return factory(env, **agent_kwargs)
    path = Path(key)
    model = _model_path(path)
    if model is None:
        if path.is_dir():
            files = "/".join(f"model.{s}" for s in sorted(_LOADERS)) or "model file"
            raise AgentError(f"agent {key!r}: the folder exists but is no run: it holds no {files} (a run "
                             f"directory holds config.json and {files}; an RL Zoo log folder ENV.zip and "
                             "ENV/config.yml)")
        if path.suffix.lower().lstrip(".") in _LOADERS:
            raise AgentError(f"agent model {key!r} not found; allowed: {allowed_agents()}")
        raise AgentError(f"unknown agent {key!r}; allowed: {allowed_agents()}")
    if not model.is_file():
        raise AgentError(f"agent model {str(model)!r} not found; allowed: {allowed_agents()}")
    loader = _import(_LOADERS[model.suffix.lower().lstrip(".")], f"policy loader for {model.suffix}")
    _check_kwargs(loader, agent_kwargs, f"model {str(model)!r}", skip=2)
    return loader(model, env, **agent_kwargs)


__all__ = ["AGENT_GROUP", "LOADER_GROUP", "AgentError", "AgentSpec", "allowed_agents", "make_agent",
           "register_agent", "register_policy_loader", "registered_agents", "resolves"]
