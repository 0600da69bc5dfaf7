"""OmniVTA's adaptive fusion policy (AFP) and the agent that runs it.

* :mod:`.configuration`: the AFP's settings (``AFP``, ``TRAIN``): DP's image encoder, proprio
  MLP and U-Net, the LTD encoder, the fusion and where the touch comes from (:class:`TouchConfig`);
* :mod:`.touch`: the TactileVAE latents and the world model's prediction of every plan, computed
  the same way for training windows (cached) and at run time;
* :mod:`.modeling`: the LTD encoder, the contact-gated fusion and :class:`.modeling.AFPPolicy`,
  the core's diffusion head on the fused condition, trained with the action loss and 0.2 x the
  contact BCE.

The agent ``omnivta_no_rltc`` is the AFP alone: every 4 control steps (15 Hz) it plans a chunk
of 6 actions from the window's two wrist frames and proprio samples and the touch of
:class:`.touch.TouchState`; the chunk is interpolated to 60 Hz like DP's. Its checkpoints are
``omnivta/policy/checkpoints/<family>.pt`` (``vtbench train --agent omnivta_no_rltc --task
FAMILY --install``); each records the sha256 of the TactileVAE, visual autoencoder and predictor
it was trained on, and loading it beside other committed components is refused.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from vtbench.omnivta.policy.configuration import AFP, INFERENCE_STEPS, TRAIN, TouchConfig
from vtbench.omnivta.policy.modeling import AFPPolicy
from vtbench.omnivta.policy.touch import (
    CONDITION_STEPS,
    CURRENT_LATENT,
    PREDICTED_LATENTS,
    WINDOW_FRAMES,
    AFPWindows,
    TouchModels,
    TouchState,
)

from vtbench.agents.checkpoint import CheckpointMismatchError
from vtbench.agents.runtime import ObservationHistory
from vtbench.data.tactile_clips import PAD_KEYS
from vtbench.learning.agent import DiffusionPolicyAgent, TrainingRun
from vtbench.learning.policy import window_to_batch

TOUCH_CHECKPOINTS = "touch_checkpoints"  # the checkpoint's extra entry: the touch models' sha256


class OmniVTANoRLTCAgent(DiffusionPolicyAgent):
    """OmniVTA without the reflexive controller: the AFP's chunks (see the module docstring)."""

    name = "omnivta_no_rltc"
    policy_config = AFP
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    policy_class = AFPPolicy

    def __init__(self, checkpoint: str | Path | None = None, inference_steps: int | None = None):
        super().__init__(checkpoint, inference_steps)
        self.features = (*self.features, *PAD_KEYS)
        # 24 tactile frames (the encoder's context) and the proprio of every control step of
        # the world model's condition; the policy's two proprio samples are taken from it.
        self._history_args = dict(
            visual_frames=AFP.observation.visual_frames,
            tactile_frames=WINDOW_FRAMES,
            proprio_samples=CONDITION_STEPS,
            proprio_stride=1,
        )
        self.history = ObservationHistory(**self._history_args)
        self.touch: dict[TouchConfig, TouchState] = {}
        for m in self.models.values():
            config = m.config.touch
            if config not in self.touch:
                self.touch[config] = TouchState(TouchModels(config))
            expected = self.touch[config].models.checkpoints
            trained = m.checkpoint.extra.get(TOUCH_CHECKPOINTS)
            if trained != expected:
                raise CheckpointMismatchError(
                    f"checkpoint {m.checkpoint.path} was trained on the touch models {trained}; "
                    f"the committed ones are {expected}: retrain it on them"
                )
        self.last_contact_probability = float("nan")
        self.last_tactile_weight = float("nan")

    def on_reset(self, spec, seed: int) -> None:
        super().on_reset(spec, seed)
        self.touch[self.active.config.touch].reset(seed, spec.env_kwargs.get("embodiment"))

    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        m = self.active
        touch = self.touch[m.config.touch](window, self.history.step)
        # The policy's proprio samples are the camera frames' (DP's), every camera period.
        n = m.config.observation.proprio_samples
        stride = max(1, round(self.control_hz / self.spec.camera_hz))
        policy_window = dict(window)
        policy_window["proprio"] = window["proprio"][-1 - stride * (n - 1) :: stride]
        batch = window_to_batch(policy_window, m.config.observation, m.normalizer)
        for key in (CURRENT_LATENT, PREDICTED_LATENTS):
            batch[key] = torch.from_numpy(touch[key].astype(np.float32))[None]
        gen = torch.Generator().manual_seed(int(self.seed) * 10_007 + self.plans)
        chunk = m.policy.sample(batch, gen, self.inference_steps)[0].numpy()
        encoder = m.policy.encoder
        self.last_contact_probability = float(torch.sigmoid(encoder.last_contact_logit[0]))
        self.last_tactile_weight = float(encoder.last_tactile_weight[0].mean())
        return m.normalizer.unnormalize_action(chunk).astype(np.float64)

    @classmethod
    def prepare_training(cls, family, data, steps=None, seed=None, overrides=None) -> TrainingRun:
        """DP's camera and proprio windows with the touch of every sample added (computed once
        per set with the committed touch models, cached under ``runs/cache/afp``)."""
        run = super().prepare_training(family, data, steps, seed, overrides)
        models = TouchModels(run.policy.touch)
        latent = models.vae.cfg.latent_dim
        if latent != run.policy.latent_channels:
            raise ValueError(
                f"the TactileVAE has {latent} latent channels; the AFP is configured for "
                f"{run.policy.latent_channels} (policy.latent_channels)"
            )
        extra: dict[str, Any] = {**run.extra, TOUCH_CHECKPOINTS: models.checkpoints}
        return dataclasses.replace(
            run,
            train_set=AFPWindows(run.train_set, models, progress=True),
            val_set=AFPWindows(run.val_set, models),
            extra=extra,
        )


AGENT = {"omnivta_no_rltc": OmniVTANoRLTCAgent}
