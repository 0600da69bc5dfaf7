"""Learned components: models that are not agents, trained and loaded by name.

OmniVTA's policy stands on models that are trained and measured on their own before any agent
uses them (a tactile tokenizer, a world model) and baselines of their tables (a PointNet
autoencoder). A :class:`Component` says how to train one (``vtbench train --component NAME``,
the agents' entry point and trainer), where its committed checkpoint lives and how to load it
(:func:`load_component`, so an agent asks for ``"tactile_vae"`` rather than a path), and which
table measures it (``vtbench components table NAME``). Components are found like in-tree agents:
any module of ``vtbench.baselines`` / ``vtbench.omnivta`` that defines ``COMPONENT``, a
:class:`Component` or a dict of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtbench.core.errors import unknown_name


@dataclass(frozen=True)
class Component:
    """One learned component (see the module docstring).

    ``train(out=None, data=None, steps=None, resume=False, overrides=None, install=False,
    progress=True) -> summary``; ``load(checkpoint=None) -> model`` (None: the committed
    checkpoint); ``table(directory) -> Path`` writes its measurement table, if it has one.
    """

    name: str
    description: str
    train: Callable[..., dict[str, Any]]
    load: Callable[..., Any]
    checkpoint: Path
    table: Callable[..., Path] | None = None


_FOUND: dict[str, Component] | None = None


def components(refresh: bool = False) -> dict[str, Component]:
    """Every in-tree component, by name."""
    global _FOUND
    if _FOUND is None or refresh:
        from vtbench.agents.registry import in_tree_modules

        found: dict[str, Component] = {}
        for module, _, _ in in_tree_modules():
            spec = getattr(module, "COMPONENT", None)
            items = spec.values() if isinstance(spec, dict) else [spec] if spec else []
            for c in items:
                found.setdefault(c.name, c)
        _FOUND = found
    return dict(_FOUND)


def get_component(name: str) -> Component:
    found = components()
    if name not in found:
        raise unknown_name("component", name, sorted(found))
    return found[name]


def load_component(name: str, checkpoint: str | Path | None = None):
    """The trained component ``name`` from ``checkpoint`` (default: its committed one)."""
    c = get_component(name)
    path = Path(checkpoint) if checkpoint is not None else c.checkpoint
    if not path.exists():
        raise FileNotFoundError(
            f"component {name!r} has no checkpoint at {path}; train it with: "
            f"vtbench train --component {name} --install"
        )
    return c.load(path)
