"""OmniVTA's adaptive fusion policy (AFP), its reflexive controller (RLTC) and the agents.

* :mod:`.configuration`: the AFP's settings (``AFP``, ``TRAIN``): DP's image encoder, proprio
  MLP and U-Net, the LTD encoder, the fusion and where the touch comes from (:class:`TouchConfig`);
* :mod:`.touch`: the TactileVAE latents and the world model's prediction of every plan, computed
  the same way for training windows (cached) and at run time;
* :mod:`.modeling`: the LTD encoder, the contact-gated fusion and :class:`.modeling.AFPPolicy`,
  the core's diffusion head on the fused condition, trained with the action loss and 0.2 x the
  contact BCE;
* :mod:`.reflex`: the RLTC, its samples (recovery residuals, zero-target normal contact) and
  its held-out error.

The agent ``omnivta_no_rltc`` is the AFP alone: every 4 control steps (15 Hz) it plans a chunk
of 6 actions from the window's two wrist frames and proprio samples and the touch of
:class:`.touch.TouchState`; the chunk is interpolated to 60 Hz like DP's. Its checkpoints are
``omnivta/policy/checkpoints/<family>.pt`` (``vtbench train --agent omnivta_no_rltc --task
FAMILY --install``); each records the sha256 of the TactileVAE, visual autoencoder and predictor
it was trained on, and loading it beside other committed components is refused.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from vtbench.omnivta.policy.configuration import (
    AFP,
    FAMILY_SETTINGS,
    INFERENCE_STEPS,
    REFLEX_TRAIN,
    TRAIN,
    TouchConfig,
)
from vtbench.omnivta.policy.modeling import AFPPolicy
from vtbench.omnivta.policy.reflex import current_frame_latent, latent_index, past_deltas
from vtbench.omnivta.policy.touch import (
    CONDITION_STEPS,
    CURRENT_LATENT,
    PREDICTED_LATENTS,
    WINDOW_FRAMES,
    AFPWindows,
    TouchModels,
    TouchState,
)

from vtbench.agents.checkpoint import CheckpointError, CheckpointMismatchError
from vtbench.agents.runtime import ObservationHistory
from vtbench.data.tactile_clips import PAD_KEYS
from vtbench.data.torch_dataset import GRIPPER_WIDTH_KEY
from vtbench.learning.agent import EARLIER_STAGES_SECONDS, DiffusionPolicyAgent, TrainingRun
from vtbench.learning.config import with_overrides
from vtbench.learning.policy import planning_width, window_to_batch

TOUCH_CHECKPOINTS = "touch_checkpoints"  # the checkpoint's extra entry: the touch models' sha256


class OmniVTANoRLTCAgent(DiffusionPolicyAgent):
    """OmniVTA without the reflexive controller: the AFP's chunks (see the module docstring)."""

    name = "omnivta_no_rltc"
    policy_config = AFP
    train_config = TRAIN
    family_settings = FAMILY_SETTINGS
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    policy_class = AFPPolicy

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        inference_steps: int | None = None,
        prediction_noise: float = 0.0,
    ):
        super().__init__(checkpoint, inference_steps)
        if prediction_noise < 0:
            raise ValueError(f"prediction_noise={prediction_noise!r} must be >= 0")
        # The paper's "success against prediction accuracy": Gaussian noise of this std (in
        # the standardised latent units) added to every predicted latent, seeded per plan.
        self.prediction_noise = float(prediction_noise)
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

    def reads_tactile_fields(self, model) -> bool:
        return True  # through the TactileVAE, whose latent map is sized by the lattice

    def on_reset(self, spec, seed: int) -> None:
        super().on_reset(spec, seed)
        self.touch[self.active.config.touch].reset(seed, spec.env_kwargs.get("embodiment"))

    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        m = self.active
        touch = self.touch[m.config.touch](window, self.history.step)
        if self.prediction_noise > 0:
            gen = np.random.default_rng([int(self.seed), self.history.step, 0x0D15])
            predicted = touch[PREDICTED_LATENTS].astype(np.float32)
            noise = gen.normal(0.0, self.prediction_noise, predicted.shape)
            touch = {**touch, PREDICTED_LATENTS: (predicted + noise).astype(np.float16)}
        # The policy's proprio samples are the camera frames' (DP's), every camera period.
        n = m.config.observation.proprio_samples
        stride = max(1, round(self.control_hz / self.spec.camera_hz))
        policy_window = dict(window)
        policy_window["proprio"] = window["proprio"][-1 - stride * (n - 1) :: stride]
        batch = window_to_batch(policy_window, m.config.observation, m.normalizer)
        for key in (CURRENT_LATENT, PREDICTED_LATENTS):
            batch[key] = torch.from_numpy(touch[key].astype(np.float32))[None]
        self.planned_touch = batch
        gen = torch.Generator().manual_seed(int(self.seed) * 10_007 + self.plans)
        chunk = m.policy.sample(batch, gen, self.inference_steps)[0].numpy()
        encoder = m.policy.encoder
        self.last_contact_probability = float(torch.sigmoid(encoder.last_contact_logit[0]))
        self.last_tactile_weight = float(encoder.last_tactile_weight[0].mean())
        width = planning_width(window, m.config.observation)
        return m.normalizer.unnormalize_action(chunk, width).astype(np.float64)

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
        extra: dict[str, Any] = {
            **run.extra,
            TOUCH_CHECKPOINTS: models.checkpoints,
            "stage": "policy",
        }
        return dataclasses.replace(
            run,
            train_set=AFPWindows(run.train_set, models, progress=True),
            val_set=AFPWindows(run.val_set, models),
            extra=extra,
        )


class OmniVTAAgent(OmniVTANoRLTCAgent):
    """OmniVTA: the AFP's chunks plus the RLTC's residual every control step
    (:mod:`.reflex`). ``scale`` overrides the checkpoint's residual scale (0: the AFP alone, as
    ``omnivta_no_rltc`` runs it)."""

    name = "omnivta"
    reflex_train_config = REFLEX_TRAIN
    config_sections = ("policy", "train", "reflex_train")

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        inference_steps: int | None = None,
        scale: float | None = None,
        prediction_noise: float = 0.0,
    ):
        super().__init__(checkpoint, inference_steps, prediction_noise)
        for m in self.models.values():
            if m.checkpoint.extra.get("stage") != "reflex":
                raise CheckpointError(
                    f"checkpoint {m.checkpoint.path} holds the AFP without a trained RLTC; run "
                    f"it as omnivta_no_rltc, or train both stages with: vtbench train --agent "
                    f"omnivta --task {m.context.family}"
                )
        self.scale_given = scale
        self._executed: deque[np.ndarray] = deque(maxlen=1)
        self._expected: dict[int, torch.Tensor] = {}
        self.last_residual = np.zeros(7)

    def on_reset(self, spec, seed: int) -> None:
        super().on_reset(spec, seed)
        reflex = self.active.config.reflex
        self.residual_scale = reflex.scale if self.scale_given is None else float(self.scale_given)
        self._executed = deque([np.zeros(7)] * (reflex.history + 1), maxlen=reflex.history + 1)

    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        chunk = super().plan(window)
        self._expected = {}  # f_p per predicted latent of this plan, computed when first needed
        return chunk

    def correct(self, obs: dict[str, np.ndarray], slow_action: np.ndarray) -> np.ndarray:
        m = self.active
        models = self.touch[m.config.touch].models
        fields = np.stack([np.asarray(obs[p], np.float32)[None] for p in PAD_KEYS])
        current = torch.from_numpy(current_frame_latent(models, fields).astype(np.float32))
        past = past_deltas(np.stack(self._executed), obs["proprio"])
        predicted = self.planned_touch[PREDICTED_LATENTS]
        k = latent_index(self._since_plan, predicted.shape[1])
        with torch.no_grad():
            if k not in self._expected:
                self._expected[k] = m.policy.reflex.expected(predicted[:, k])
            residual = m.policy.reflex.residual(
                current, self._expected[k], torch.from_numpy(past)[None]
            )
        self.last_residual = residual[0].numpy().astype(np.float64)
        return self.last_residual

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        action = super().act(obs)
        self._executed.append(np.asarray(action, np.float64))
        return action

    @classmethod
    def fit(cls, run: TrainingRun, policy: AFPPolicy, out: Path, resume: bool, progress: bool):
        """Stage 1 trains the AFP into ``out/afp``; its EMA weights then give the slow actions of
        the recovery targets, and stage 2 trains the RLTC into ``out`` with the AFP frozen (both
        stages resume)."""
        from vtbench.omnivta.policy.reflex import RecoverySamples, ResidualError

        first = cls.trainer(run, policy, out / "afp", progress)
        afp = first.run(resume=resume)
        policy.load_state_dict(first.ema.model.state_dict())
        policy.set_stage("reflex")
        config = run.policy.reflex
        steps = cls.inference_steps
        samples = [
            RecoverySamples(ds, ds.models, config, slow_actions(ds, policy, steps), run.train.seed)
            for ds in (run.train_set, run.val_set)
        ]
        stage_cfg = with_overrides(cls.reflex_train_config, "reflex_train", run.overrides)
        reflex_run = dataclasses.replace(run, train_set=samples[0], val_set=samples[1])
        extra = {
            "stage": "reflex",
            "afp_eval": afp["eval"],
            EARLIER_STAGES_SECONDS: afp["train_seconds"],
            "recovery_samples": samples[0].recovery_samples,
            "reflex_samples": len(samples[0]),
        }
        second = cls.trainer(reflex_run, policy, out, progress, stage_cfg, extra, ResidualError())
        return {**second.run(resume=resume), "afp": afp}


def slow_actions(windows: AFPWindows, policy: AFPPolicy, inference_steps: int | None):
    """``rows -> (N, 7)``: the AFP's executed action at each (episode, step), as the agent
    would have executed it there: the plan at the step's anchor from that window, sampled with
    the agent's noise (episode seed, plan index), un-normalised and interpolated to the step."""
    from vtbench.agents.runtime import interpolate_chunk
    from vtbench.learning.trainer import collate

    period = windows.camera_every  # the agent plans every camera period

    def run(rows):
        chunks: dict[tuple[int, int], np.ndarray] = {}
        out = []
        policy.eval()
        for i, t in rows:
            anchor = t - t % period
            if (i, anchor) not in chunks:
                batch = collate(windows, [windows.sample_of(i, anchor)])
                seed = int(windows.episodes[i].attrs["seed"])
                gen = torch.Generator().manual_seed(seed * 10_007 + anchor // period)
                chunk = policy.sample(batch, gen, inference_steps)[0].numpy()
                width = batch[GRIPPER_WIDTH_KEY].numpy()[0]
                chunk = windows.normalizer.unnormalize_action(chunk, width).astype(np.float64)
                chunks[(i, anchor)] = interpolate_chunk(chunk, 15.0, windows.control_hz, period)
            out.append(chunks[(i, anchor)][t - anchor])
        policy.train()
        return np.stack(out) if out else np.zeros((0, 7))

    return run


AGENT = {"omnivta": OmniVTAAgent, "omnivta_no_rltc": OmniVTANoRLTCAgent}
