"""Agents by name: built-ins, in-tree agent folders and out-of-tree entry points.

Where names come from, in order of precedence (a later source never shadows an earlier one):

1. Built-ins: ``expert`` (the env task's scripted expert), ``random`` and ``sb3`` (any
   Stable-Baselines3 policy zip).
2. :func:`register_agent` calls (notebooks, tests).
3. In-tree agent folders: any module or package ``vtbench.baselines.<name>`` or
   ``vtbench.omnivta.<name>`` (and the packages ``vtbench.baselines`` / ``vtbench.omnivta``
   themselves) that defines ``AGENT``: either a factory (registered under the module's last name
   component, or under ``AGENT_NAME`` if the module sets it) or a dict ``{name: factory}`` (one
   module offering several variants, e.g. ``omnivta`` and ``omnivta_no_rltc``).
4. Out-of-tree packages through the entry-point group ``vtbench.agents``::

       [project.entry-points."vtbench.agents"]
       my_policy = "my_package.agent:make_agent"

A factory is called as ``factory(**options)``, plus ``checkpoint=PATH`` when a checkpoint is given,
and returns an object following :class:`vtbench.agents.protocol.Agent`.

The names of the paper's methods are reserved (:data:`RESERVED`): they plug in later through the
in-tree folders without an edit here; asking for one before it is installed says so.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import pkgutil
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtbench.agents.protocol import Agent
from vtbench.core.errors import UnknownNameError, unknown_name

ENTRY_POINT_GROUP = "vtbench.agents"
IN_TREE_PACKAGES = ("vtbench.baselines", "vtbench.omnivta")

RESERVED: dict[str, str] = {
    "dp": "Diffusion Policy, wrist RGB only (vtbench.baselines.dp)",
    "dp_tactile": "Diffusion Policy + PCA tactile features (vtbench.baselines.dp_tactile)",
    "kinedex": "KineDex, joint action/force prediction (vtbench.baselines.kinedex)",
    "forcemimic": "ForceMimic, point cloud + wrench (vtbench.baselines.forcemimic)",
    "rdp": "Reactive Diffusion Policy (vtbench.baselines.rdp)",
    "omnivta": "OmniVTA with the reflexive latent tactile controller (vtbench.omnivta)",
    "omnivta_no_rltc": "OmniVTA without the reflexive controller (vtbench.omnivta)",
}


@dataclass(frozen=True)
class AgentEntry:
    """One available agent name: where it comes from and how to get its factory."""

    name: str
    source: str
    load: Callable[[], Callable[..., Any]]
    description: str = ""


def _builtin_expert():
    from vtbench.agents.builtin import ExpertAgent

    return ExpertAgent


def _builtin_random():
    from vtbench.agents.builtin import RandomAgent

    return RandomAgent


def _builtin_sb3():
    from vtbench.agents.sb3 import SB3Agent

    return SB3Agent


_BUILTINS: dict[str, AgentEntry] = {
    "expert": AgentEntry(
        "expert",
        "builtin",
        _builtin_expert,
        "the task's scripted expert (privileged state + tactile)",
    ),
    "random": AgentEntry(
        "random",
        "builtin",
        _builtin_random,
        "uniform random actions, gripper open (option gripper='random')",
    ),
    "sb3": AgentEntry(
        "sb3",
        "builtin",
        _builtin_sb3,
        "a Stable-Baselines3 policy zip (--checkpoint PATH.zip; vtbench rl train writes one)",
    ),
}
_REGISTERED: dict[str, AgentEntry] = {}
_DISCOVERED: dict[str, AgentEntry] | None = None


def register_agent(name: str, factory: Callable[..., Any], description: str = "") -> None:
    """Registers an agent factory under ``name`` for this process."""
    if name in _BUILTINS:
        raise ValueError(f"agent name {name!r} is a built-in and cannot be re-registered")
    _REGISTERED[name] = AgentEntry(name, "registered", lambda: factory, description)


def unregister_agent(name: str) -> None:
    _REGISTERED.pop(name, None)


def is_registered(name: str) -> bool:
    """Whether ``name`` comes from a :func:`register_agent` call (made in this process only)."""
    return name in _REGISTERED


def _doc_line(obj) -> str:
    doc = (getattr(obj, "__doc__", None) or "").strip()
    return doc.splitlines()[0] if doc else ""


def _from_module(module, default_name: str, source: str) -> dict[str, AgentEntry]:
    spec = getattr(module, "AGENT", None)
    if spec is None:
        return {}
    if isinstance(spec, dict):
        return {
            str(n): AgentEntry(str(n), source, (lambda f=f: f), _doc_line(f))
            for n, f in spec.items()
        }
    if not callable(spec):
        warnings.warn(f"{source}: AGENT is neither a factory nor a dict; ignored", stacklevel=3)
        return {}
    name = str(getattr(module, "AGENT_NAME", default_name))
    return {name: AgentEntry(name, source, lambda: spec, _doc_line(spec) or _doc_line(module))}


def _broken(name: str, source: str, exc: BaseException) -> AgentEntry:
    def load():
        raise ImportError(f"agent {name!r} ({source}) failed to import: {exc!r}") from exc

    return AgentEntry(name, source, load, f"import failed: {exc!r}")


def in_tree_modules(on_error: Callable[[str, str, BaseException], None] | None = None):
    """``(module, short name, module name)`` of the in-tree packages (:data:`IN_TREE_PACKAGES`)
    and of every public module or package directly in them, imported; a module that fails to
    import goes to ``on_error(short name, module name, exc)`` (default: a warning) and is
    skipped. Agents (``AGENT``) and learned components (``COMPONENT``) are found this way."""
    for pkg_name in IN_TREE_PACKAGES:
        try:
            pkg = importlib.import_module(pkg_name)
        except ImportError:
            continue
        yield pkg, pkg_name.rsplit(".", 1)[-1], pkg_name
        for info in pkgutil.iter_modules(getattr(pkg, "__path__", [])):
            if info.name.startswith("_"):
                continue
            mod_name = f"{pkg_name}.{info.name}"
            try:
                module = importlib.import_module(mod_name)
            except Exception as exc:
                if on_error is not None:
                    on_error(info.name, mod_name, exc)
                warnings.warn(f"in-tree module {mod_name} failed to import: {exc!r}", stacklevel=2)
                continue
            yield module, info.name, mod_name


def _scan_in_tree() -> dict[str, AgentEntry]:
    found: dict[str, AgentEntry] = {}

    def reserve_broken(name, mod_name, exc):
        if name in RESERVED:
            found.setdefault(name, _broken(name, mod_name, exc))

    for module, name, mod_name in in_tree_modules(reserve_broken):
        for agent, entry in _from_module(module, name, mod_name).items():
            found.setdefault(agent, entry)
    return found


def _scan_entry_points() -> dict[str, AgentEntry]:
    found: dict[str, AgentEntry] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        src = f"entry point {ep.value}"
        dist = getattr(ep, "dist", None)
        if dist is not None:
            src += f" ({dist.metadata['Name']})"
        found.setdefault(ep.name, AgentEntry(ep.name, src, ep.load, ""))
    return found


def agent_entries(refresh: bool = False) -> dict[str, AgentEntry]:
    """Every available agent, by name (see the module docstring for the sources)."""
    global _DISCOVERED
    if _DISCOVERED is None or refresh:
        discovered: dict[str, AgentEntry] = {}
        for source in (_scan_in_tree(), _scan_entry_points()):
            for name, entry in source.items():
                discovered.setdefault(name, entry)
        _DISCOVERED = discovered
    out = dict(_BUILTINS)
    for source in (_REGISTERED, _DISCOVERED):
        for name, entry in source.items():
            out.setdefault(name, entry)
    return out


def available_agents(refresh: bool = False) -> list[str]:
    return sorted(agent_entries(refresh))


def get_agent_factory(name: str, refresh: bool = False) -> Callable[..., Any]:
    for fixed in (_BUILTINS, _REGISTERED):  # no need to import every in-tree agent for these
        if name in fixed:
            return fixed[name].load()
    entries = agent_entries(refresh)
    if name not in entries and not refresh:
        entries = agent_entries(refresh=True)  # something may have been installed meanwhile
    if name not in entries:
        valid = sorted(entries)
        if name in RESERVED:
            raise UnknownNameError(
                f"agent {name!r} is reserved for {RESERVED[name]} and is not installed yet; "
                f"valid agents: {', '.join(valid)}"
            )
        raise unknown_name("agent", name, valid)
    return entries[name].load()


def make_agent(name: str, checkpoint: str | None = None, **options: Any):
    """Builds the agent ``name`` (optionally from ``checkpoint``) and checks it is an Agent."""
    factory = get_agent_factory(name)
    kwargs = dict(options)
    if checkpoint is not None:
        kwargs["checkpoint"] = checkpoint
    agent = factory(**kwargs)
    check_agent(agent, name)
    return agent


def check_agent(agent, name: str = "") -> None:
    if isinstance(agent, Agent):
        return
    missing = [a for a in ("features", "reset", "act") if not hasattr(agent, a)]
    raise TypeError(
        f"agent {name or type(agent).__name__!r} does not follow vtbench.agents.protocol.Agent; "
        f"missing: {', '.join(missing)}"
    )


def checkpoint_hash(checkpoint: str | Path | None) -> str | None:
    """sha256 of a checkpoint file, or of a directory's files (relative paths and contents)."""
    if checkpoint is None:
        return None
    path = Path(checkpoint)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()
