"""The reflexive latent tactile controller (RLTC): a one-step residual on touch, at 60 Hz.

The paper's section 4.4. Every control step it reads

* the **current tactile frame** of both pads, repeated 4 times (one latent step of the causal
  TactileVAE) and encoded: the latent map of touch *now*, standardised like the AFP's;
* the **predicted latents of the current chunk** (the plan's prediction), upsampled 4x in time
  (nearest) to one per control step: the touch the slow policy expects over the chunk;
* the **past h executed actions as deltas in the TCP frame**: translation and rotation rotated
  into the current TCP frame, the gripper as the change of its width target;

encodes the two latent maps with its own LTD encoder (``f_c``, ``f_p``, ``f_p - f_c``: how touch
now departs from what the plan expects) and returns a 7-D residual from a 3-layer MLP. The final
action is ``slow + scale * residual``. The agent replans every 4 control steps, like every
chunked agent here, so it reads the first predicted latent; a longer execution horizon reads
the later ones.

**Training** (:class:`RecoverySamples`): the expert's recovery steps after a perturbation (the
standard sets' ``recovery`` labels) with the target "the expert's action minus the slow
policy's action at that step" (the AFP's plan at the step's anchor, sampled with the noise the
agent would draw there, interpolated to the step as the agent executes it), and normal steps
with target zero, drawn ``normal_per_recovery`` per recovery step: in contact, inside the
family's tactile band and not recovering (``RLTCConfig.zero_targets``: ``"in_band"`` adds the
free motion outside the interaction window, ``"all"`` every step not recovering). The loss is
the MSE over the 7 action dimensions.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset
from vtbench.omnivta.policy.configuration import RLTCConfig
from vtbench.omnivta.policy.touch import CURRENT_LATENT, PREDICTED_LATENTS, TouchModels

from vtbench.data.tactile_clips import PAD_KEYS
from vtbench.learning.trainer import ACTION_NAMES, HeldOutMetric
from vtbench.sim.camera import rotation_from_columns

FRAMES_PER_LATENT = 4
EXPECTED_LATENT = "expected_latent"  # (B, P, C, h, w): the plan's predicted latent for this step
PAST_ACTIONS = "past_actions"  # (B, h, 7): the executed actions as TCP-frame deltas
RESIDUAL = "residual"  # (B, 7): the target residual (env action units)


def latent_index(step_in_chunk: int, latents: int) -> int:
    """The predicted latent that stands for control step ``step_in_chunk`` of a chunk (0 = the
    plan's step): the prediction upsampled 4x, nearest, the last held past its end."""
    return min(int(step_in_chunk) // FRAMES_PER_LATENT, int(latents) - 1)


def past_deltas(actions: np.ndarray, proprio: np.ndarray) -> np.ndarray:
    """The RLTC's action history (h, 7) from the last h + 1 executed actions (oldest first;
    zeros before the episode start) and the current proprio vector: translation and rotation
    rotated from the world into the TCP frame, the gripper as the change of its target."""
    actions = np.asarray(actions, np.float64)
    p = np.asarray(proprio, np.float64)
    world_from_tcp = rotation_from_columns(p[3:6], p[6:9])
    out = np.empty((len(actions) - 1, 7))
    out[:, :3] = actions[1:, :3] @ world_from_tcp
    out[:, 3:6] = actions[1:, 3:6] @ world_from_tcp
    out[:, 6] = np.diff(actions[:, 6])
    return out.astype(np.float32)


def current_frame_latent(models: TouchModels, frames: np.ndarray) -> np.ndarray:
    """The standardised float16 latent (N, pads, C, h, w) of tactile frames (pads, N, rows,
    cols, 3), each repeated 4 times through the encoder."""
    pads, n = frames.shape[:2]
    repeated = np.repeat(frames.reshape(pads * n, 1, *frames.shape[2:]), FRAMES_PER_LATENT, axis=1)
    z = models.encode_tactile(repeated)[:, -1]  # (pads * N, C, h, w)
    return models.standardise(z.reshape(pads, n, *z.shape[1:]).transpose(0, 1))


def zero_target_steps(
    rule: str, recovery: np.ndarray, out_of_band: np.ndarray, contact: np.ndarray
) -> np.ndarray:
    """The steps that may be drawn as zero-target samples under ``RLTCConfig.zero_targets``:
    never a recovering step; ``"all"`` every other, ``"in_band"`` those not out of the band
    (free motion outside the interaction window is not out of band), ``"contact"`` those also
    in contact."""
    normal = ~recovery
    if rule != "all":
        normal &= ~out_of_band
    if rule == "contact":
        normal &= contact
    return normal


class RLTC(nn.Module):
    """(current (B, P, C, h, w), expected (B, P, C, h, w), past (B, h, 7)) -> (B, 7)."""

    def __init__(self, latent_channels: int, config: RLTCConfig = RLTCConfig()):
        super().__init__()
        from vtbench.omnivta.policy.modeling import LTDEncoder

        self.config = config
        self.ltd = LTDEncoder(latent_channels, config.ltd)
        layers, width = [], self.ltd.out_dim + 7 * config.history
        for hidden in config.hidden:
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        layers.append(nn.Linear(width, 7))
        self.mlp = nn.Sequential(*layers)
        nn.init.zeros_(self.mlp[-1].weight)  # starts as no correction
        nn.init.zeros_(self.mlp[-1].bias)

    def expected(self, latent: torch.Tensor) -> torch.Tensor:
        """f_p (B, width) of the predicted latent of a control step (B, P, C, h, w); the agent
        computes it once per predicted step."""
        return self.ltd.predicted_features(latent[:, None])

    def residual(self, current: torch.Tensor, f_p: torch.Tensor, past: torch.Tensor):
        f_t = self.ltd.combine(self.ltd.current_features(current), f_p)
        return self.mlp(torch.cat([f_t, past.flatten(1)], dim=-1))

    def forward(self, current, expected, past) -> torch.Tensor:
        return self.residual(current, self.expected(expected), past)

    def loss(self, batch) -> torch.Tensor:
        pred = self(batch[CURRENT_LATENT], batch[EXPECTED_LATENT], batch[PAST_ACTIONS])
        return ((pred - batch[RESIDUAL]) ** 2).mean()


class ResidualError(HeldOutMetric):
    """The RLTC's held-out RMSE per action dimension beside the targets' RMS (the error of no
    correction at all)."""

    value_key = "rmse"
    reference_key = "rms"
    names = ACTION_NAMES
    title = "held-out residual RMSE / target RMS"

    def __call__(self, model, dataset, indices, seed: int):
        from vtbench.learning.trainer import collate

        batch = collate(dataset, indices)
        with torch.no_grad():
            pred = model.reflex(batch[CURRENT_LATENT], batch[EXPECTED_LATENT], batch[PAST_ACTIONS])
        target = batch[RESIDUAL]
        rmse = ((pred - target) ** 2).mean(0).sqrt().numpy()
        return rmse, (target**2).mean(0).sqrt().numpy()


class RecoverySamples(Dataset):
    """The RLTC's training samples of a set of AFP windows (see the module docstring).

    ``windows``: :class:`vtbench.omnivta.policy.touch.AFPWindows`; ``slow_action(rows)``: the
    slow policy's executed action at each (episode index, step) of ``rows`` (env units)."""

    def __init__(self, windows, models: TouchModels, config: RLTCConfig, slow_action, seed: int):
        from vtbench.data import episode_file

        rng = np.random.default_rng([int(seed), 0x2E71])
        h = config.history
        rows, targets, currents, pasts, anchors, offsets = [], [], [], [], [], []
        for i, file in enumerate(windows.files):
            ep = episode_file.load_episode(
                file, (*PAD_KEYS, "proprio", "contact", windows.action_key), state=False
            )
            labels = ep.labels
            if "recovery" not in labels:
                raise ValueError(
                    f"{file} has no recovery labels; label the set with: vtbench data label "
                    f"{windows.root}"
                )
            # Labels and contact are per observation (0..n); step t acts on observation t.
            n = ep.n_steps
            steps = np.arange(n)
            recovery = labels["recovery"][:n].astype(bool)
            normal = zero_target_steps(
                config.zero_targets,
                recovery,
                labels["out_of_band"][:n].astype(bool),
                ep.streams["contact"].data[:n].astype(bool),
            )
            rec = steps[recovery]
            k = min(len(normal.nonzero()[0]), config.normal_per_recovery * len(rec))
            chosen = np.sort(np.concatenate([rec, rng.choice(steps[normal], k, replace=False)]))
            if not len(chosen):
                continue
            actions = ep.streams[windows.action_key].data.astype(np.float64)
            padded = np.concatenate([np.zeros((h + 1, 7)), actions])
            proprio = ep.streams["proprio"].at(chosen)
            for t, p in zip(chosen, proprio, strict=True):
                pasts.append(past_deltas(padded[t : t + h + 1], p))
            fields = np.stack([ep.streams[pad].at(chosen) for pad in PAD_KEYS])
            currents.append(current_frame_latent(models, fields))
            anchors.extend(windows.row_of(i, int(t) - int(t) % FRAMES_PER_LATENT) for t in chosen)
            offsets.extend(int(t) % FRAMES_PER_LATENT for t in chosen)
            is_rec = recovery[chosen]
            targets.append(np.where(is_rec[:, None], actions[chosen], 0.0))
            rows.extend((i, int(t), bool(r)) for t, r in zip(chosen, is_rec, strict=True))
        if not rows:
            raise ValueError(f"no recovery or normal steps in {windows.root}")
        self.rows = rows
        self.stats = windows.stats  # the policy's normaliser, saved with the checkpoint
        self.current = np.concatenate(currents)
        self.past = np.stack(pasts)
        self.anchor = np.asarray(anchors)
        self.offset = np.asarray(offsets)  # the step's index in its chunk
        self.predicted = windows.touch[PREDICTED_LATENTS]
        target = np.concatenate(targets).astype(np.float32)
        recovering = np.array([r for _, _, r in rows])
        slow = slow_action([(i, t) for i, t, r in rows if r])
        target[recovering] -= np.asarray(slow, np.float32)
        self.target = target
        self.recovery_samples = int(recovering.sum())

    def __len__(self) -> int:
        return len(self.rows)

    def expected(self, idx: int) -> np.ndarray:
        """The plan's predicted latent for sample ``idx``'s step (float16)."""
        predicted = self.predicted[self.anchor[idx]]
        return predicted[latent_index(self.offset[idx], len(predicted))]

    def __getitem__(self, idx: int) -> dict[str, torch.Tensor]:
        return {
            CURRENT_LATENT: torch.from_numpy(self.current[idx].astype(np.float32)),
            EXPECTED_LATENT: torch.from_numpy(self.expected(idx).astype(np.float32)),
            PAST_ACTIONS: torch.from_numpy(self.past[idx]),
            RESIDUAL: torch.from_numpy(self.target[idx]),
        }
