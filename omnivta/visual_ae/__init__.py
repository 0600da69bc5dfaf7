"""The world model's visual latents: a small image autoencoder trained here (the paper's
pretrained SD-VAE cannot be downloaded); ``vtbench train --component visual_ae``."""

from vtbench.omnivta.visual_ae.configuration import VisualAEConfig
from vtbench.omnivta.visual_ae.modeling import VisualAE
from vtbench.omnivta.visual_ae.training import CHECKPOINT_DIR, TRAIN_CONFIG, load_model, train

from vtbench.learning.components import Component, component_trainer

COMPONENT = Component(
    "visual_ae",
    "Image autoencoder of the wrist frames (96x96 -> 6x6x8): the world model's visual latents",
    component_trainer("visual_ae", train, VisualAEConfig(), TRAIN_CONFIG, CHECKPOINT_DIR),
    load_model,
    CHECKPOINT_DIR / "visual_ae.pt",
)

__all__ = ["COMPONENT", "VisualAE", "VisualAEConfig"]
