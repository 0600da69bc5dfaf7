"""rdp: Reactive Diffusion Policy (Xue et al., RSS 2025), the paper's slow-fast baseline.

:mod:`.modeling` holds its asymmetric tokenizer (a latent code of an action chunk, decoded at the
control rate with that step's touch) and :class:`.modeling.RDPPolicy`, the tokenizer joined to a
latent diffusion policy; :mod:`.configuration` its sizes and the two training stages.

At run time the slow policy plans every 4 control steps (15 Hz) from the observation window:
DDIM samples the chunk's latent codes. Every control step (60 Hz) the GRU decoder turns the code
of the current 15 Hz period and the touch of *this* step (both pads' PCA features of the current
marker field) into the action, its hidden state carried from the plan on, as in training where a
chunk is decoded from a fresh state. So a contact change between two plans changes the very next
action, which DP+tactile, whose chunk is fixed at plan time, cannot do.
"""

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from vtbench.baselines.rdp.configuration import (
    INFERENCE_STEPS,
    POLICY,
    TOKENIZER_TRAIN,
    TRAIN,
)
from vtbench.baselines.rdp.modeling import RDPPolicy

from vtbench.learning.agent import EARLIER_STAGES_SECONDS, DiffusionPolicyAgent, TrainingRun
from vtbench.learning.config import with_overrides
from vtbench.learning.policy import planning_width, window_to_batch
from vtbench.learning.trainer import TrainConfig, collate

LATENT_RANGE_WINDOWS = 4096  # training chunks whose codes set the latent range


class RDPAgent(DiffusionPolicyAgent):
    """Reactive Diffusion Policy (checkpoints: baselines/rdp/checkpoints/<family>.pt)."""

    name = "rdp"
    policy_config = POLICY
    train_config = TRAIN
    tokenizer_train_config: ClassVar[TrainConfig] = TOKENIZER_TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    policy_class = RDPPolicy
    config_sections = ("policy", "train", "tokenizer_train")

    # -- running ---------------------------------------------------------------------------------
    def plan(self, window: dict[str, np.ndarray]) -> torch.Tensor:
        m = self.active
        if m.policy.stage != "policy":
            raise ValueError(
                f"checkpoint {m.checkpoint.path} holds RDP's tokenizer stage only; run the "
                f"model.pt that the policy stage wrote"
            )
        batch = window_to_batch(window, m.config.observation, m.normalizer, m.state_columns)
        gen = torch.Generator().manual_seed(int(self.seed) * 10_007 + self.plans)
        self._plan_width = planning_width(window, m.config.observation)  # the chunk's base
        return m.policy.plan_latents(batch, gen, self.inference_steps)[0]

    def schedule(self, plan: torch.Tensor) -> torch.Tensor:
        self._hidden = None  # the decoder starts every chunk from a fresh state, as in training
        return plan

    def slow_action(self, obs: dict[str, np.ndarray], j: int) -> np.ndarray:
        """Decodes this control step's action from the plan's code and this step's touch."""
        m = self.active
        per_code = m.config.tokenizer.steps_per_latent
        fields = {
            key: torch.from_numpy(
                m.normalizer.standardize(key, np.asarray(obs[key], np.float32)[None, None])
            )
            for key in m.policy.tactile_keys
        }
        with torch.no_grad():
            touch = m.policy.touch(fields)[:, 0]
            code = self._slow[min(j // per_code, len(self._slow) - 1)][None]
            action, self._hidden = m.policy.tokenizer.decode_step(code, touch, self._hidden)
        action = m.normalizer.unnormalize_action(action[0].numpy(), self._plan_width)
        return action.astype(np.float64)

    # -- training --------------------------------------------------------------------------------
    @classmethod
    def fit(
        cls, run: TrainingRun, policy: RDPPolicy, out: Path, resume: bool, progress: bool
    ) -> dict[str, Any]:
        """Stage 1 trains the tokenizer into ``out/tokenizer``; its EMA weights then fix the
        codes' range on training chunks, and stage 2 trains the latent policy into ``out`` on
        the frozen tokenizer (both stages resume)."""
        stage_cfg = with_overrides(cls.tokenizer_train_config, "tokenizer_train", run.overrides)
        policy.set_stage("tokenizer")
        # The tokenizer reads the chunk's actions and touch only: its batches skip the images.
        images_free = dataclasses.replace(
            run, train_set=run.train_set.without_images(), val_set=run.val_set.without_images()
        )
        first = cls.trainer(
            images_free, policy, out / "tokenizer", progress, stage_cfg, {"stage": "tokenizer"}
        )
        tokenizer = first.run(resume=resume)
        policy.load_state_dict(first.ema.model.state_dict())
        rng = np.random.default_rng([run.train.seed, 0x1A7E])
        idx = rng.integers(0, len(run.train_set), LATENT_RANGE_WINDOWS)
        chunks = torch.cat(
            [collate(run.train_set, idx[i : i + 256])["action"] for i in range(0, len(idx), 256)]
        )
        policy.fit_latent_range(chunks)
        policy.set_stage("policy")
        extra = {
            "stage": "policy",
            "tokenizer_eval": tokenizer["eval"],
            EARLIER_STAGES_SECONDS: tokenizer["train_seconds"],
        }
        second = cls.trainer(run, policy, out, progress, extra=extra)
        return {**second.run(resume=resume), "tokenizer": tokenizer}


AGENT = RDPAgent
