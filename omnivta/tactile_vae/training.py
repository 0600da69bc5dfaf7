"""Training the TactileVAE (and its PointNet baseline): the data recipe and one resumable run
through the shared trainer.

``vtbench train --component tactile_vae|tactile_pointnet [--out DIR] [--steps N] [--resume]
[--set model.FIELD=VALUE] [--install]``.

Data (:class:`ClipRecipe`; the paper trains on 20% of its demonstrations plus interactions with
ten extra objects): both pads of every fifth training episode of each family's standard set
(``vtbench data build``), cut to the span in which the pad touches something, plus probe-bench
sessions (presses, slides and twists of a sphere, a flat punch and a cylinder, which no
demonstration touches) on each of the three sensors. The standard sets are recorded with the
Xense pad, so the GelSight Mini and Tac3D lattices are learnt from the probe bench alone; the
implicit decoder serves all three with one set of weights. Held out: every second test-split
episode of each family (up to :attr:`ClipRecipe.held_out_episodes`) and probe sessions of other
seeds. Clips are 8 steps (two latent steps) every 4 steps.

The run is :class:`vtbench.learning.trainer.Trainer` (seeded, resumable after SIGINT / SIGTERM,
EMA, loss and held-out curves) with :class:`vtbench.learning.reconstruction.ReconstructionError`
as its held-out metric: per sensor, the field L2 of the reconstructions beside that of a zero
field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from vtbench.omnivta.tactile_vae.baselines import PointNetAE, PointNetConfig
from vtbench.omnivta.tactile_vae.configuration import TactileVAEConfig
from vtbench.omnivta.tactile_vae.modeling import TactileVAE

from vtbench.agents.checkpoint import TrainingContext
from vtbench.data.tactile_clips import TactileClips, demonstration_sources, probe_sources
from vtbench.eval.protocols import FAMILIES, SENSORS
from vtbench.learning.config import OptimConfig
from vtbench.learning.reconstruction import ReconstructionError
from vtbench.learning.trainer import TrainConfig, Trainer, run_config

DEFAULT_DATA = "runs/data/standard"
DEFAULT_OUT = "runs/train/{model}"
MODELS = ("tactile_vae", "tactile_pointnet")  # the trainable tactile field models
CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"  # committed: <model>.pt
HELD_OUT_SEED = 1_000_000  # probe sessions of held-out clips start at this seed


@dataclass(frozen=True)
class ClipRecipe:
    """Which tactile clips the TactileVAE trains and is measured on (see the module docstring)."""

    families: tuple[str, ...] = FAMILIES
    demo_every: int = 5  # every fifth training episode of a family: 20%
    sensors: tuple[str, ...] = SENSORS
    probe_sessions: int = 200  # per sensor, for training (19 clips each)
    held_out_episodes: int = 8  # per family, from its test split
    held_out_probe_sessions: int = 20  # per sensor
    frames: int = 8
    stride: int = 4


TRAIN_CONFIG = TrainConfig(
    steps=3000,
    batch_size=32,
    checkpoint_every=250,
    eval_every=500,
    eval_windows=256,
    storage_dtype="float32",
    optim=OptimConfig(lr=1e-3, warmup_steps=200, total_steps=3000, weight_decay=1e-6),
)


def build_clips(recipe: ClipRecipe, data_root: str | Path, held_out: bool) -> TactileClips:
    """The training (or held-out) clips of ``recipe`` from the standard sets under
    ``data_root/<family>`` and the probe bench."""
    root = Path(data_root)
    sources = []
    for family in recipe.families:
        if not (root / family / "dataset.json").exists():
            raise FileNotFoundError(
                f"no standard {family} set under {root / family}; build it with: "
                f"vtbench data build --families {family}"
            )
        if held_out:
            sources += demonstration_sources(
                root / family, "test", every=2, limit=recipe.held_out_episodes
            )
        else:
            sources += demonstration_sources(root / family, "train", every=recipe.demo_every)
    for sensor in recipe.sensors:
        first = HELD_OUT_SEED if held_out else 0
        n = recipe.held_out_probe_sessions if held_out else recipe.probe_sessions
        sources += probe_sources(sensor, range(first, first + n))
    return TactileClips(sources, recipe.frames, recipe.stride)


CONFIGS = {"tactile_vae": TactileVAEConfig, "tactile_pointnet": PointNetConfig}


def build_model(name: str, config=None):
    """A fresh model of ``name`` (:data:`MODELS`) with its config (the default if None)."""
    if name not in CONFIGS:
        raise ValueError(f"unknown tactile model {name!r}; valid: {', '.join(MODELS)}")
    cfg = config or CONFIGS[name]()
    return (TactileVAE if name == "tactile_vae" else PointNetAE)(cfg), cfg


def load_model(path: str | Path):
    """A trained :data:`MODELS` model from its ``model.pt`` (EMA weights, eval mode), and its
    checkpoint."""
    from vtbench.learning.components import load_trained
    from vtbench.learning.config import config_from_dict

    def build(ckpt):
        name = ckpt.extra["component"]
        return build_model(name, config_from_dict(CONFIGS[name], ckpt.configs["model"]))[0]

    return load_trained(path, MODELS, build)


def train(
    model: str = "tactile_vae",
    out: str | Path | None = None,
    data_root: str | Path = DEFAULT_DATA,
    steps: int | None = None,
    resume: bool = False,
    recipe: ClipRecipe = ClipRecipe(),
    config=None,
    train_config: TrainConfig = TRAIN_CONFIG,
    progress: bool = True,
) -> dict[str, Any]:
    """Trains one ``model`` on ``recipe``'s clips; returns the trainer's summary."""
    out = Path(out or DEFAULT_OUT.format(model=model))
    train_config = run_config(train_config, steps)
    train_set = build_clips(recipe, data_root, held_out=False)
    val_set = build_clips(recipe, data_root, held_out=True)
    torch.manual_seed(train_config.seed)  # the initial weights
    net, config = build_model(model, config)
    net.fit(train_set.all_fields())
    hands = sorted({s.embodiment for s in train_set.sources} - {"bench"})
    context = TrainingContext(
        family=tuple(recipe.families), sensor=tuple(recipe.sensors), embodiment=tuple(hands)
    )
    trainer = Trainer(
        net,
        train_set,
        val_set,
        train_config,
        out,
        context,
        configs={"model": config, "clips": recipe},
        extra={
            "component": model,
            "parameters": net.num_parameters,
            "train_clips": train_set.summary(),
            "held_out_clips": val_set.summary(),
            "input_scale": np.asarray(net.scale).round(6).tolist(),
        },
        progress=progress,
        metric=ReconstructionError(val_set.sensors),
    )
    return trainer.run(resume=resume)


def component_trainer(name: str):
    """``name``'s ``Component.train`` (:func:`vtbench.learning.components.component_trainer`)."""
    from vtbench.learning.components import component_trainer as entry

    def run(out, data, steps, resume, config, train_config, **kw):
        return train(
            name,
            out,
            data or DEFAULT_DATA,
            steps,
            resume,
            config=config,
            train_config=train_config,
            **kw,
        )

    return entry(name, run, CONFIGS[name](), TRAIN_CONFIG, CHECKPOINT_DIR)
