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


def component_trainer(
    name: str, train: Callable[..., dict[str, Any]], model_config, train_config, checkpoint_dir
) -> Callable[..., dict[str, Any]]:
    """A :attr:`Component.train` from a component's own ``train(out, data, steps, resume,
    config, train_config, **kw) -> summary``: ``overrides`` (``--set``) of ``model.*`` go to
    ``model_config`` and of ``train.*`` to ``train_config``; ``install`` copies the trained
    model (and its sha256 sidecar) to ``checkpoint_dir/<name>.pt``."""

    def run(out=None, data=None, steps=None, resume=False, overrides=None, install=False, **kw):
        import shutil

        from vtbench.agents.checkpoint import sidecar_path
        from vtbench.learning.config import with_overrides

        overrides = dict(overrides or {})
        unknown = sorted(k for k in overrides if k.split(".")[0] not in ("model", "train"))
        if unknown:
            raise ValueError(f"{name} takes model.<field> and train.<field> overrides: {unknown}")
        summary = train(
            out,
            data,
            steps,
            resume,
            config=with_overrides(model_config, "model", overrides),
            train_config=with_overrides(train_config, "train", overrides),
            **kw,
        )
        if install:
            dest = Path(checkpoint_dir) / f"{name}.pt"
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(summary["model"], dest)
            shutil.copyfile(sidecar_path(summary["model"]), sidecar_path(dest))
            summary["installed"] = str(dest)
        return summary

    return run


def load_trained(path: str | Path, names: tuple[str, ...], build: Callable[[Any], Any]):
    """A trained component model from its ``model.pt``: ``build(checkpoint)`` makes the module
    from the saved configs, the EMA weights are loaded, and it is returned in eval mode with
    gradients off, beside the checkpoint. ``names``: the components the file may hold."""
    from vtbench.agents.checkpoint import load_model_checkpoint

    ckpt = load_model_checkpoint(path)
    name = ckpt.extra.get("component")
    if name not in names:
        raise ValueError(f"{path} is not a {' / '.join(names)} checkpoint (component {name!r})")
    model = build(ckpt)
    model.load_state_dict(ckpt.state_dict)
    return model.eval().requires_grad_(False), ckpt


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
