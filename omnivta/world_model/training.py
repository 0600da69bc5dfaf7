"""Training the visuo-tactile world model: one model for all six families.

``vtbench train --component world_model [--out DIR] [--steps N] [--resume] [--set model.F=V]
[--install]``; the table's variants train the same way into their own ``--out``
(``--set model.action_encoding=3d_abs``, ``model.objective=mse``, ...).

Data (:class:`omnivta.world_model.data.WindowRecipe`): every training episode of each family's
standard set, encoded with the committed TactileVAE and visual autoencoder (cached), cut into
windows of 2 + 6 latent steps every 2 steps; held out: windows of the first 12 test-split
episodes of each family. The run is the shared trainer's (seeded, resumable, EMA) with
:class:`LatentError` as its held-out metric.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from vtbench.omnivta.world_model.configuration import WorldModelConfig
from vtbench.omnivta.world_model.data import (
    LatentWindows,
    WindowRecipe,
    family_latents,
    file_sha,
    wrist_camera,
)
from vtbench.omnivta.world_model.modeling import WorldModel

from vtbench.agents.checkpoint import TrainingContext
from vtbench.learning.config import OptimConfig
from vtbench.learning.trainer import HeldOutMetric, TrainConfig, Trainer, collate, run_config

DEFAULT_DATA = "runs/data/standard"
DEFAULT_OUT = "runs/train/world_model"
CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
EMBODIMENTS = ("xarm7", "tacumi")
REPORT_STEPS = (2, 4, 6)
COMPONENTS = (
    "world_model",
    "world_model_mse",
)  # the paper's prediction table: latent steps 2, 4 and 6

TRAIN_CONFIG = TrainConfig(
    steps=4000,
    batch_size=16,
    checkpoint_every=250,
    eval_every=500,
    eval_windows=96,
    storage_dtype="float32",
    optim=OptimConfig(lr=5e-4, warmup_steps=200, total_steps=4000, weight_decay=0.0),
)


class LatentError(HeldOutMetric):
    """Held-out RMSE of the predicted tactile latents (standardised units) at latent steps 2, 4
    and 6, beside that of holding the last conditioning latent."""

    value_key = "rmse"
    reference_key = "hold_last_rmse"
    names = tuple(f"step{k}" for k in REPORT_STEPS)
    title = "held-out latent RMSE / holding the last latent"

    @torch.no_grad()
    def __call__(self, model, dataset, indices, seed: int) -> tuple[np.ndarray, np.ndarray]:
        batch = collate(dataset, indices)
        g = torch.Generator().manual_seed(int(seed))
        c = model.cfg.history
        scale = model.tactile_scale[:, None, None]
        truth = batch["tactile"][:, c:] / scale
        pred = model.predict(batch, generator=g) / scale
        held = (batch["tactile"][:, c - 1 : c] / scale).expand_as(truth)
        rows = [k - 1 for k in REPORT_STEPS]

        def rmse(x: torch.Tensor) -> np.ndarray:
            err = ((x - truth) ** 2).transpose(0, 1).flatten(1).mean(1).sqrt()
            return err[rows].numpy()

        return rmse(pred), rmse(held)


def encoders(vae_checkpoint=None, visual_checkpoint=None):
    """The frozen TactileVAE and visual autoencoder, and the key their latents are cached by."""
    from vtbench.learning.components import get_component, load_component

    vae_path = Path(vae_checkpoint or get_component("tactile_vae").checkpoint)
    vis_path = Path(visual_checkpoint or get_component("visual_ae").checkpoint)
    vae = load_component("tactile_vae", vae_path)
    vis = load_component("visual_ae", vis_path)
    return vae, vis, {"tactile_vae": file_sha(vae_path), "visual_ae": file_sha(vis_path)}


def build_windows(
    recipe: WindowRecipe,
    cfg: WorldModelConfig,
    data_root,
    held_out: bool,
    encoded=None,
    held_out_split: str | None = "test",
) -> LatentWindows:
    """Training windows (the train split), or held-out ones: the first
    ``recipe.held_out_episodes`` of ``held_out_split`` (None: every episode of a set collected
    for measurement only, such as the unseen-position set)."""
    vae, vis, key = encoded or encoders()
    episodes = []
    for family in recipe.families:
        split, limit = (held_out_split, recipe.held_out_episodes) if held_out else ("train", None)
        episodes += family_latents(data_root, family, split, vae, vis, key, limit)
    cameras = {e: wrist_camera(e) for e in EMBODIMENTS} if cfg.action_encoding == "2d" else {}
    stride = recipe.held_out_stride if held_out else recipe.stride
    return LatentWindows(episodes, cfg.history, cfg.horizon, stride, cfg.action_encoding, cameras)


def build_model(cfg: WorldModelConfig, windows: LatentWindows) -> WorldModel:
    sample = windows[0]
    return WorldModel(
        cfg,
        tuple(sample["tactile"].shape[1:]),
        tuple(sample["visual"].shape[1:]),
        len(sample["action"]),
    )


def load_model(path: str | Path) -> WorldModel:
    """A trained world model (or its MSE baseline) from its ``model.pt`` (EMA weights, eval
    mode)."""
    from vtbench.learning.components import load_trained
    from vtbench.learning.config import config_from_dict

    def build(ckpt):
        shapes = ckpt.extra["shapes"]
        return WorldModel(
            config_from_dict(WorldModelConfig, ckpt.configs["model"]),
            tuple(shapes["tactile"]),
            tuple(shapes["visual"]),
            int(shapes["action_steps"]),
        )

    return load_trained(path, COMPONENTS, build)[0]


def train(
    out: str | Path | None = None,
    data: str | Path | None = None,
    steps: int | None = None,
    resume: bool = False,
    config: WorldModelConfig = WorldModelConfig(),
    train_config: TrainConfig = TRAIN_CONFIG,
    recipe: WindowRecipe = WindowRecipe(),
    progress: bool = True,
) -> dict[str, Any]:
    out = Path(out or (f"{DEFAULT_OUT}_mse" if config.objective == "mse" else DEFAULT_OUT))
    train_config = run_config(train_config, steps)
    encoded = encoders()
    root = data or DEFAULT_DATA
    train_set = build_windows(recipe, config, root, held_out=False, encoded=encoded)
    val_set = build_windows(recipe, config, root, held_out=True, encoded=encoded)
    torch.manual_seed(train_config.seed)
    net = build_model(config, train_set)
    eps = train_set.episodes
    net.fit(np.concatenate([e.tactile for e in eps]), np.concatenate([e.visual for e in eps]))
    hands = sorted({e.embodiment for e in eps})
    sample = train_set[0]
    trainer = Trainer(
        net,
        train_set,
        val_set,
        train_config,
        out,
        TrainingContext(family=tuple(recipe.families), sensor="xense", embodiment=tuple(hands)),
        configs={"model": config, "windows": recipe},
        extra={
            "component": "world_model_mse" if config.objective == "mse" else "world_model",
            "parameters": net.num_parameters,
            "encoders": encoded[2],
            "shapes": {
                "tactile": list(sample["tactile"].shape[1:]),
                "visual": list(sample["visual"].shape[1:]),
                "action_steps": len(sample["action"]),
            },
            "train_windows": train_set.summary(),
            "held_out_windows": val_set.summary(),
        },
        progress=progress,
        metric=LatentError(),
    )
    return trainer.run(resume=resume)
