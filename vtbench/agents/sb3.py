"""The ``sb3`` agent: any Stable-Baselines3 policy saved as a zip, run through the agent protocol.

``vtbench evaluate --agent sb3 --checkpoint runs/rl/probe/seed0/model.zip`` brings a policy
trained with SB3 (by ``vtbench rl train`` or by anyone) into the evaluation protocols and the
leaderboard. The zip's sidecar ``model.json`` (written by ``vtbench rl train``) names the
algorithm and the env kwargs the policy was trained with (observation mode, privileged state,
sensor) and the action entries it commands (``vtbench rl train --actions``: the others are held
at 0); without it, pass them as agent options (``--agent-option algo=SAC --agent-option
env_kwargs='{"obs_mode": "tactile"}'``). Actions are the policy's deterministic ones.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.agents.protocol import EpisodeSpec
from vtbench.rl import ACTION_SETS, ActionSubset

# The env kwargs that decide what a policy observes, taken from the sidecar; the others (episode
# length, sensor, embodiment) stay the protocol's to set.
OBSERVATION_KWARGS = ("obs_mode", "privileged", "image_size")


def sidecar(model_zip: str | Path) -> Path:
    return Path(model_zip).with_suffix(".json")


class SB3Agent:
    """Runs an SB3 policy zip; see the module docstring."""

    def __init__(
        self,
        checkpoint: str | None = None,
        algo: str | None = None,
        env_kwargs: dict[str, Any] | None = None,
        deterministic: bool = True,
    ):
        import stable_baselines3

        if checkpoint is None:
            raise ValueError(
                "the sb3 agent needs --checkpoint PATH.zip (a Stable-Baselines3 model; "
                "vtbench rl train writes one)"
            )
        path = Path(checkpoint)
        if not path.is_file():
            raise FileNotFoundError(f"SB3 model {path} does not exist")
        meta = json.loads(sidecar(path).read_text()) if sidecar(path).is_file() else {}
        algo = algo or meta.get("algo")
        if algo is None:
            raise ValueError(
                f"{path} has no sidecar {sidecar(path).name} naming its algorithm; pass "
                f"--agent-option algo=PPO (or SAC, TD3, ...)"
            )
        cls = getattr(stable_baselines3, str(algo).upper(), None)
        if cls is None:
            raise ValueError(f"stable_baselines3 has no algorithm {algo!r}")
        self.model = cls.load(str(path), device="cpu")
        self.env_id = meta.get("env_id")
        if env_kwargs is None:  # what the policy reads; training-only kwargs stay in the sidecar
            trained = meta.get("env_kwargs", {})
            env_kwargs = {k: trained[k] for k in OBSERVATION_KWARGS if k in trained}
        self.env_kwargs = dict(env_kwargs)
        self.features = tuple(getattr(self.model.observation_space, "spaces", {}))
        self.deterministic = bool(deterministic)
        # A policy trained on a subset of the action entries (``vtbench rl train --actions``).
        self.action_dims = tuple(ACTION_SETS[meta.get("actions", "full")])

    def reset(self, spec: EpisodeSpec, seed: int) -> None:
        missing = sorted(set(self.features) - set(spec.observation_keys))
        if missing:
            raise ValueError(
                f"the SB3 policy reads {missing}, which {spec.env_id} does not provide here; "
                f"it was trained with env kwargs {self.env_kwargs}"
            )

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        action, _ = self.model.predict(
            {k: obs[k] for k in self.features}, deterministic=self.deterministic
        )
        return ActionSubset.expand(np.asarray(action, np.float32), self.action_dims)
