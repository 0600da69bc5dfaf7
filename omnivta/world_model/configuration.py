"""Visuo-tactile world model settings (frozen, saved in its checkpoints).

The paper's VTWM has 271.57M parameters and trains for 100,000 steps on GPUs; the default here is
sized for one CPU core (see ``WorldModelConfig`` and ``modeling.py`` for the measured costs) with
the paper's structure: two spatio-temporal diffusion transformer streams (tactile latents of both
pads, visual latents), the past ``history`` latent steps as conditioning frames through the
temporal mask, a shared multimodal condition, and the masked diffusion + dynamic-aware +
amplitude-weighted losses. ``action_encoding``, ``dynamic_weight`` / ``amplitude_weight`` and
``joint_generation`` select the paper's world-model ablations.
"""

from __future__ import annotations

from dataclasses import dataclass

from vtbench.learning.config import DiffusionConfig

ACTION_ENCODINGS = ("2d", "3d_abs", "3d_rel")


@dataclass(frozen=True)
class WorldModelConfig:
    history: int = 2  # c: conditioning latent steps (8 tactile frames, 2 camera frames)
    horizon: int = 6  # predicted latent steps (24 tactile frames, 0.4 s)
    width: int = 64  # token width of both streams
    depth: int = 2  # spatio-temporal blocks per stream
    heads: int = 4
    mlp_ratio: int = 2
    # The condition's history of end-effector positions: the control steps of the conditioning
    # window (history * 4 = 8), as image-plane projections ("2d", the paper's), 3-D positions in
    # the world ("3d_abs") or 3-D positions relative to the current one ("3d_rel").
    action_encoding: str = "2d"
    joint_generation: bool = True  # train the visual stream beside the tactile one
    dynamic_weight: float = 1.0  # lambda_dyn (the paper's 1.0; 0 turns the term off)
    amplitude_weight: float = 1.0  # lambda_amp (the paper's 1.0)
    # Inference: DDIM steps from noise (the prediction of one chunk must stay within 40 ms on
    # one core); latents are standardised, so samples are not clipped.
    diffusion: DiffusionConfig = DiffusionConfig(inference_steps=4, clip_sample=0.0)
    objective: str = "diffusion"  # "mse": the table's deterministic predictor of the same size

    def __post_init__(self):
        if self.action_encoding not in ACTION_ENCODINGS:
            raise ValueError(
                f"action_encoding {self.action_encoding!r}; valid: {', '.join(ACTION_ENCODINGS)}"
            )
        if self.objective not in ("diffusion", "mse"):
            raise ValueError(f"objective {self.objective!r}; valid: diffusion, mse")
        if self.history < 1 or self.horizon < 1:
            raise ValueError("history and horizon must be at least one latent step")
