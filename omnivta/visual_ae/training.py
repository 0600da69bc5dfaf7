"""Training the visual autoencoder on the standard datasets' wrist frames.

``vtbench train --component visual_ae [--out DIR] [--steps N] [--resume] [--set ...] [--install]``.

Data (:class:`FrameRecipe`): every second wrist frame (7.5 Hz) of every fifth training episode of
each family's standard set; held out: every fourth frame of up to eight test-split episodes per
family. The run is the shared trainer's (seeded, resumable, EMA); its held-out metric is the
pixel RMSE (in [0, 1] units) beside that of predicting the mean training image.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset
from vtbench.omnivta.visual_ae.configuration import VisualAEConfig
from vtbench.omnivta.visual_ae.modeling import VisualAE

from vtbench.agents.checkpoint import TrainingContext
from vtbench.data import episode_file
from vtbench.data.torch_dataset import dataset_files
from vtbench.eval.protocols import FAMILIES
from vtbench.learning.config import OptimConfig
from vtbench.learning.trainer import HeldOutMetric, TrainConfig, Trainer, run_config

DEFAULT_DATA = "runs/data/standard"
DEFAULT_OUT = "runs/train/visual_ae"
CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
IMAGE_KEY = "rgb_wrist"


@dataclass(frozen=True)
class FrameRecipe:
    """Which wrist frames the autoencoder trains and is measured on."""

    families: tuple[str, ...] = FAMILIES
    demo_every: int = 5  # every fifth training episode of a family
    frame_every: int = 2  # every second camera frame of an episode
    held_out_episodes: int = 8  # per family, from its test split
    held_out_frame_every: int = 4


TRAIN_CONFIG = TrainConfig(
    steps=2000,
    batch_size=32,
    checkpoint_every=250,
    eval_every=500,
    eval_windows=256,
    storage_dtype="float32",
    optim=OptimConfig(lr=1e-3, warmup_steps=200, total_steps=2000, weight_decay=1e-6),
)


class Frames(Dataset):
    """Camera frames in memory, (N, H, W, 3) uint8; ``ds[i]`` is ``{"image": tensor}``."""

    def __init__(self, images: np.ndarray, origins: list[str]):
        if not len(images):
            raise ValueError("no camera frames")
        self.images = np.ascontiguousarray(images)
        self.origins = list(origins)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, idx: int) -> dict:
        return {"image": torch.from_numpy(self.images[idx])}

    def summary(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.origins:
            out[o] = out.get(o, 0) + 1
        return dict(sorted(out.items()))


def read_frames(files: list[Path], every: int) -> np.ndarray:
    """Every ``every``-th wrist frame of each episode file, stacked."""
    out = [episode_file.load_episode(p, (IMAGE_KEY,), state=False) for p in files]
    return [ep.streams[IMAGE_KEY].data[::every] for ep in out if IMAGE_KEY in ep.streams]


def build_frames(recipe: FrameRecipe, data_root: str | Path, held_out: bool) -> Frames:
    root = Path(data_root)
    images, origins = [], []
    for family in recipe.families:
        if not (root / family / "dataset.json").exists():
            raise FileNotFoundError(
                f"no standard {family} set under {root / family}; build it with: "
                f"vtbench data build --families {family}"
            )
        if held_out:
            files = dataset_files(root / family, "test")[: recipe.held_out_episodes]
            chunks = read_frames(files, recipe.held_out_frame_every)
        else:
            files = dataset_files(root / family, "train")[:: recipe.demo_every]
            chunks = read_frames(files, recipe.frame_every)
        for c in chunks:
            images.append(c)
            origins += [family] * len(c)
    return Frames(np.concatenate(images), origins)


class PixelError(HeldOutMetric):
    """Held-out pixel RMSE ([0, 1] units) beside that of the mean training image."""

    value_key = "rmse"
    reference_key = "mean_image_rmse"
    names = ("rgb",)
    title = "held-out pixel RMSE / RMSE of the mean image"

    def __init__(self, train_set: Frames):
        self.mean = train_set.images[:: max(1, len(train_set) // 2000)].mean(0) / 255.0

    @torch.no_grad()
    def __call__(self, model, dataset, indices, seed: int) -> tuple[np.ndarray, np.ndarray]:
        images = torch.from_numpy(dataset.images[indices])
        mean, _ = model.encode(images)
        truth = images.float().numpy() / 255.0
        err = float(np.sqrt(((model.decode(mean).numpy() - truth) ** 2).mean()))
        ref = float(np.sqrt(((self.mean - truth) ** 2).mean()))
        return np.array([err]), np.array([ref])


def load_model(path: str | Path) -> VisualAE:
    """A trained autoencoder from its ``model.pt`` (EMA weights, eval mode)."""
    from vtbench.learning.components import load_trained
    from vtbench.learning.config import config_from_dict

    def build(ckpt):
        return VisualAE(config_from_dict(VisualAEConfig, ckpt.configs["model"]))

    return load_trained(path, ("visual_ae",), build)[0]


def train(
    out: str | Path | None = None,
    data: str | Path | None = None,
    steps: int | None = None,
    resume: bool = False,
    config: VisualAEConfig = VisualAEConfig(),
    train_config: TrainConfig = TRAIN_CONFIG,
    recipe: FrameRecipe = FrameRecipe(),
    progress: bool = True,
) -> dict[str, Any]:
    out = Path(out or DEFAULT_OUT)
    train_config = run_config(train_config, steps)
    train_set = build_frames(recipe, data or DEFAULT_DATA, held_out=False)
    val_set = build_frames(recipe, data or DEFAULT_DATA, held_out=True)
    torch.manual_seed(train_config.seed)
    net = VisualAE(config)
    h, w = train_set.images.shape[1:3]
    context = TrainingContext(
        family=tuple(recipe.families), sensor=(), embodiment=(), image_size=(h, w)
    )
    trainer = Trainer(
        net,
        train_set,
        val_set,
        train_config,
        out,
        context,
        configs={"model": config, "frames": recipe},
        extra={
            "component": "visual_ae",
            "parameters": net.num_parameters,
            "train_frames": train_set.summary(),
            "held_out_frames": val_set.summary(),
        },
        progress=progress,
        metric=PixelError(train_set),
    )
    return trainer.run(resume=resume)
