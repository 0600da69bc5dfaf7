"""OmniVTA's visuo-tactile world model: two spatio-temporal diffusion transformer streams that
predict the next six tactile latent steps (``world_model``), and the prediction table's
deterministic baseline of the same size (``world_model_mse``); ``vtbench train --component
NAME``, ``vtbench components table world_model``."""

import dataclasses

from vtbench.omnivta.world_model.configuration import WorldModelConfig
from vtbench.omnivta.world_model.modeling import WorldModel
from vtbench.omnivta.world_model.training import CHECKPOINT_DIR, TRAIN_CONFIG, load_model, train

from vtbench.learning.components import Component, component_trainer


def _table(directory="leaderboard/components"):
    from pathlib import Path

    from vtbench.omnivta.world_model.table import prediction_table, write_table

    vtwm, mse = (CHECKPOINT_DIR / f"{n}.pt" for n in ("world_model", "world_model_mse"))
    figure = Path(directory) / "world_model_generation.png"
    doc = prediction_table(vtwm, mse if mse.exists() else None, figure=figure)
    return write_table(doc, directory)


COMPONENT = {
    "world_model": Component(
        "world_model",
        "Visuo-tactile world model: two-stream spatio-temporal diffusion transformer (6 tactile "
        "latent steps ahead)",
        component_trainer("world_model", train, WorldModelConfig(), TRAIN_CONFIG, CHECKPOINT_DIR),
        load_model,
        CHECKPOINT_DIR / "world_model.pt",
        _table,
    ),
    "world_model_mse": Component(
        "world_model_mse",
        "The world model's network trained by MSE regression (the prediction table's baseline)",
        component_trainer(
            "world_model_mse",
            train,
            dataclasses.replace(WorldModelConfig(), objective="mse"),
            TRAIN_CONFIG,
            CHECKPOINT_DIR,
        ),
        load_model,
        CHECKPOINT_DIR / "world_model_mse.pt",
    ),
}

__all__ = ["COMPONENT", "WorldModel", "WorldModelConfig"]
