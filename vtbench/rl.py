"""Reinforcement learning on vtbench with Stable-Baselines3: ``vtbench rl train`` and ``plot``.

``vtbench rl train --env VT-Probe-v0 --seeds 0,1,2 --steps 200000 --workers 2`` trains one PPO
policy per seed on the env's state and touch (``obs_mode="tactile"``: proprioception and both
pads' marker fields, plus the task's privileged object state), writes per seed ``model.zip`` (with
a ``model.json`` sidecar the ``sb3`` agent reads), ``curve.csv`` (one row per finished training
episode: env steps, return, success) and, over the seeds, ``learning_curve.png`` (success rate
and return against env steps, mean and min-max spread over seeds). The policies then go through
the same protocols as every agent::

    vtbench evaluate --agent sb3 --checkpoint runs/rl/VT-Probe-v0/seed0/model.zip --protocol quick

Why PPO: its cost per env step is one forward pass, so it scales with worker processes, while
SAC's gradient step per env step would compete with the simulation for the two cores this
benchmark is sized for; the staged potential-based reward (:mod:`vtbench.core.reward`) gives it
a signal from the first motion. Why SB3's own ``SubprocVecEnv`` (forkserver) rather than
``gymnasium.make_vec``: SB3 learns from its VecEnv API; the workers build the same registered
envs. The feature extractor (:class:`TactileExtractor`) is a small convolution per pad over the
marker lattice beside an MLP over the proprioception and privileged state, standardised by
running statistics kept in the policy (:class:`RunningVectorStats`). ``--bc episodes=N`` first
clones the task's scripted expert (:func:`expert_demonstrations`, :func:`behaviour_clone`), and
``--bc anchor_steps=K`` keeps a decaying cloning loss beside PPO's (:class:`ExpertAnchor`);
``--actions position_gripper`` commands translation and gripper only (:data:`ACTION_SETS`);
``--objects train`` spreads the task's training objects over the workers. A run saves its policy
every :data:`SAVE_EVERY` env steps and continues from there when re-run.

The recipe that solves VT-Probe-v0 (README, "Reinforcement learning")::

    vtbench rl train --env VT-Probe-v0 --seeds 0,1,2 --steps 100000 --workers 1 \\
        --actions position_gripper --bc episodes=100 --bc anchor_steps=20 --ppo learning_rate=1e-4
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

ENV_KWARGS: dict[str, Any] = {"obs_mode": "tactile", "privileged": True}
TACTILE_KEYS = ("tactile_left", "tactile_right")
VECTOR_KEYS = ("proprio", "privileged")
PPO_KWARGS: dict[str, Any] = {
    "n_steps": 512,  # per worker and update
    "batch_size": 256,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "log_std_init": 0.0,  # the policy's initial log standard deviation (SB3's default)
    "open_gripper": False,  # start the policy's mean gripper command at fully open (+1)
    # Standardise the state vector by its running mean and spread over the rollouts so far
    # (:class:`RunningVectorStats`, as SB3's VecNormalize does for observations, but saved in
    # the policy). A cloned policy is standardised by its demonstrations' moments instead, kept
    # fixed: cloned on raw states, the probe policy descended 3 cm beside the block (README).
    "normalize_state": True,
}
# Behaviour cloning before PPO (``--bc episodes=40``): the policy's mean and value head are first
# fitted to the task expert's demonstrations, then PPO fine-tunes them (see :func:`behaviour_clone`).
BC_KWARGS: dict[str, Any] = {
    "episodes": 0,  # expert episodes to clone; 0: PPO from scratch
    "epochs": 30,
    "batch_size": 256,
    "learning_rate": 1e-3,
    # After cloning, each action entry's standard deviation is the fit's RMS residual on the
    # demonstrations (the Gaussian's maximum-likelihood scale), floored at min_std: exploration
    # as wide as the expert's own variability. False keeps PPO's log_std_init.
    "fit_std": True,
    "min_std": 0.01,
    # The expert anchor kept during PPO (:class:`ExpertAnchor`): cloning-loss Adam steps on the
    # demonstrations after each PPO update, at a learning rate decaying per rollout; 0: none.
    "anchor_steps": 0,
    "anchor_learning_rate": 3e-4,
    "anchor_decay": 0.99,
}
POLICY_KEYS = ("log_std_init",)  # entries of PPO_KWARGS that go to the policy, not to PPO
SETUP_KEYS = ("open_gripper", "normalize_state")  # entries applied to the built model
MIN_VECTOR_STD = 0.01  # floor of the state standardisation's spread (1 cm for positions)
GRIPPER = 6  # the env action's gripper entry (absolute width target: -1 closed, +1 open)
# The env action entries a policy commands (``--actions NAME``); the others are held at 0 (no
# rotation). "position_gripper" is Meta-World's 4-D action (TCP translation and gripper): the
# probe and grasp experts never rotate, and PPO's exploration noise on three rotation entries tilts
# the pads onto the object's edges (sensor_damage).
ACTION_SETS: dict[str, tuple[int, ...]] = {
    "full": tuple(range(7)),
    "position_gripper": (0, 1, 2, GRIPPER),
}


def _extractor_base():
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    return BaseFeaturesExtractor


class TactileExtractor(_extractor_base()):
    """Per pad: two strided 3x3 convolutions over the (rows, cols, 3) marker field (mm) and a
    linear layer; proprioception and privileged state through an MLP; concatenated.

    The state vector is standardised by buffers saved with the policy (identity until
    :class:`RunningVectorStats` sets them): positions in metres vary by
    centimetres, and an MLP fed inputs of 0.01 learns their influence on the action slowly (PPO
    on VT-Probe-v0 without it: mean return 0.66 after 200k steps, never lifting; with it 1.46
    after 150k, first lifts; see the README)."""

    def __init__(self, observation_space: gym.spaces.Dict, pad_dim: int = 32, state_dim: int = 64):
        spaces = observation_space.spaces
        vector = sum(int(np.prod(spaces[k].shape)) for k in VECTOR_KEYS if k in spaces)
        pads = [k for k in TACTILE_KEYS if k in spaces]
        super().__init__(observation_space, features_dim=pad_dim * len(pads) + state_dim)
        self.pads = pads
        self.vector_keys = [k for k in VECTOR_KEYS if k in spaces]
        self.pad_nets = nn.ModuleDict()
        for k in pads:
            rows, cols, _ = spaces[k].shape
            conv = nn.Sequential(
                nn.Conv2d(3, 16, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv2d(16, 32, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                n = conv(torch.zeros(1, 3, rows, cols)).shape[1]
            self.pad_nets[k] = nn.Sequential(conv, nn.Linear(n, pad_dim), nn.ReLU())
        self.state_net = nn.Sequential(
            nn.Linear(vector, state_dim), nn.ReLU(), nn.Linear(state_dim, state_dim), nn.ReLU()
        )
        self.register_buffer("vector_mean", torch.zeros(vector))
        self.register_buffer("vector_std", torch.ones(vector))

    def vector(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([obs[k].flatten(1) for k in self.vector_keys], dim=1)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.pad_nets[k](obs[k].permute(0, 3, 1, 2)) for k in self.pads]
        vector = (self.vector(obs) - self.vector_mean) / self.vector_std
        return torch.cat([*parts, self.state_net(vector)], dim=1)


def _drop_timestamps(env: gym.Env) -> gym.Env:
    keys = [k for k in env.observation_space.spaces if k != "timestamps"]
    return gym.wrappers.FilterObservation(env, keys)


class TermWeights(gym.Wrapper):
    """Trains on a reweighted sum of the env's reward terms (``info["reward_terms"]``): each
    term times its weight (1 for a term not named). The env, its terms and its success are
    unchanged; evaluation (``vtbench evaluate``) scores the env's own reward and success."""

    def __init__(self, env: gym.Env, weights: dict[str, float]):
        super().__init__(env)
        self.weights = {k: float(v) for k, v in weights.items()}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        terms = info["reward_terms"]
        reward = float(sum(self.weights.get(k, 1.0) * v for k, v in terms.items()))
        return obs, reward, terminated, truncated, info


def _callback_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class RunningVectorStats(_callback_base()):
    """Keeps the extractor's state standardisation at the running mean and spread of every
    rollout's state vectors. A rollout's statistics are merged when it ends and applied when the
    next one starts, so each update trains on the inputs its rollout was collected with."""

    def __init__(self):
        super().__init__()
        self.count, self.mean, self.m2 = 0, None, None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        obs = self.model.rollout_buffer.observations
        keys = self.model.policy.features_extractor.vector_keys
        v = np.concatenate([obs[k].reshape(-1, int(np.prod(obs[k].shape[2:]))) for k in keys], 1)
        n, mean = len(v), v.mean(0)
        m2 = ((v - mean) ** 2).sum(0)
        if self.count == 0:
            self.count, self.mean, self.m2 = n, mean, m2
            return
        total = self.count + n
        delta = mean - self.mean
        self.m2 = self.m2 + m2 + delta**2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.count = total

    def moments(self) -> dict[str, Any] | None:
        """The running moments, for a resumed run (:meth:`restore`)."""
        if self.count == 0:
            return None
        return {"count": self.count, "mean": self.mean.tolist(), "m2": self.m2.tolist()}

    def restore(self, moments: dict[str, Any] | None) -> None:
        if moments:
            self.count = int(moments["count"])
            self.mean, self.m2 = np.array(moments["mean"]), np.array(moments["m2"])

    def _on_rollout_start(self) -> None:
        if self.count < 2:
            return
        extractor = self.model.policy.features_extractor
        std = np.sqrt(self.m2 / (self.count - 1))
        with torch.no_grad():
            extractor.vector_mean.copy_(torch.as_tensor(self.mean, dtype=torch.float32))
            extractor.vector_std.copy_(
                torch.as_tensor(std, dtype=torch.float32).clamp_min(MIN_VECTOR_STD)
            )


class ActionSubset(gym.ActionWrapper):
    """The policy commands the env action entries of ``ACTION_SETS[name]``; the rest are 0 (no
    rotation). :meth:`expand` is the same map for a policy run outside this wrapper (the ``sb3``
    agent)."""

    def __init__(self, env: gym.Env, name: str):
        super().__init__(env)
        self.dims = action_dims(name)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (len(self.dims),), np.float32)

    @staticmethod
    def expand(action: np.ndarray, dims: tuple[int, ...]) -> np.ndarray:
        full = np.zeros(7, np.float32)
        full[list(dims)] = action
        return full

    def action(self, action):
        return self.expand(action, self.dims)


OBJECT_CHOICES = ("default", "train")


def training_objects(env_id: str) -> list[dict[str, str]]:
    """The env kwargs that select each of the task's training objects (``--objects train``)."""
    from vtbench.core.registry import task_for_env_id
    from vtbench.eval.protocols import object_kwarg

    cls = task_for_env_id(env_id)
    key = object_kwarg(cls)
    if key is None:
        raise ValueError(f"{env_id} has no objects to train on in turn; use objects='default'")
    return [{key: name} for name in cls.train_objects]


def action_dims(name: str) -> tuple[int, ...]:
    if name not in ACTION_SETS:
        raise ValueError(f"unknown action set {name!r}; valid: {', '.join(ACTION_SETS)}")
    return ACTION_SETS[name]


def _make_env(
    env_id: str,
    env_kwargs: dict[str, Any],
    weights: dict[str, float] | None = None,
    actions: str = "full",
):
    def thunk():
        import vtbench  # noqa: F401  (registers the ids in the worker)

        env = _drop_timestamps(gym.make(env_id, **env_kwargs))
        env = TermWeights(env, weights) if weights else env
        return ActionSubset(env, actions) if actions != "full" else env

    return thunk


@dataclasses.dataclass
class Demonstrations:
    """The expert's control steps as the policy sees them: observations (the PPO env's keys),
    actions, and the discounted return-to-go of the training reward (the value head's target)."""

    obs: dict[str, np.ndarray]
    actions: np.ndarray
    returns: np.ndarray
    episodes: int
    successes: int


def expert_demonstrations(
    env_id: str,
    env_kwargs: dict[str, Any],
    episodes: int,
    gamma: float,
    weights: dict[str, float] | None = None,
    variants: list[dict[str, Any]] | None = None,
) -> Demonstrations:
    """Runs the task's scripted expert for ``episodes`` episodes on collection seeds (outside
    every protocol's) through the dataset collector, and returns its steps for cloning.

    The env is the training env (same kwargs, and ``weights`` applied), so the returns are those
    of the reward PPO will see; observations are read back from the recorded streams. Episode
    ``i`` runs with the env kwargs ``variants[i % len(variants)]`` added (the training objects in
    turn, :func:`training_objects`)."""
    from vtbench.data.collect import check_collection_seeds, collection_seed, run_expert_episode

    variants = variants or [{}]
    envs = [gym.make(env_id, **{**env_kwargs, **v}) for v in variants]
    envs = [TermWeights(env, weights) if weights else env for env in envs]
    keys = [k for k in envs[0].observation_space.spaces if k != "timestamps"]
    seeds = [collection_seed(env_id, "rl-demonstration", "", i, 0) for i in range(episodes)]
    check_collection_seeds(seeds)
    obs: dict[str, list] = {k: [] for k in keys}
    actions, returns, successes = [], [], 0
    for i, seed in enumerate(seeds):
        ep = run_expert_episode(envs[i % len(envs)], seed, [], {})
        steps = np.arange(ep.attrs["n_steps"])
        for k in keys:
            obs[k].append(ep.streams[k].at(steps))
        actions.append(ep.streams["action"].data)
        rewards = ep.streams["reward"].data.astype(np.float64)
        to_go = np.zeros(len(rewards))
        running = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            running = rewards[t] + gamma * running
            to_go[t] = running
        returns.append(to_go)
        successes += int(ep.attrs["outcome"]["success"])
    for env in envs:
        env.close()
    return Demonstrations(
        obs={k: np.concatenate(v).astype(np.float32) for k, v in obs.items()},
        actions=np.concatenate(actions).astype(np.float32),
        returns=np.concatenate(returns).astype(np.float32),
        episodes=episodes,
        successes=successes,
    )


def _cloned_parameters(policy) -> list[nn.Parameter]:
    """What cloning fits: every parameter but the action's log standard deviation."""
    return [p for n, p in policy.named_parameters() if n != "log_std"]


def _heads(policy, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The policy's action mean and value for a batch, through one shared feature pass."""
    latent_pi, latent_vf = policy.mlp_extractor(policy.extract_features(obs))
    return policy.action_net(latent_pi), policy.value_net(latent_vf).squeeze(1)


def behaviour_clone(
    policy, demos: Demonstrations, epochs: int, batch_size: int, learning_rate: float, seed: int
) -> dict[str, Any]:
    """Fits the PPO policy's action mean to the expert's actions and its value head to their
    returns (MSE each, one Adam over the shared network); the log standard deviation is left at
    its initial value (:func:`train` may then set it from ``residual_rms``).

    Fine-tuning a cloned actor beside an untrained critic is known to undo the cloning in PPO's
    first updates (the advantages are noise); fitting the critic to the expert's returns first is
    the cheap guard. Returns the last epoch's mean losses and the fitted policy's RMS residual
    per action entry."""
    obs = {k: torch.as_tensor(v) for k, v in demos.obs.items()}
    actions = torch.as_tensor(demos.actions)
    returns = torch.as_tensor(demos.returns)
    optimizer = torch.optim.Adam(_cloned_parameters(policy), lr=learning_rate)
    generator = torch.Generator().manual_seed(int(seed))
    n = len(actions)
    policy.set_training_mode(True)
    for _ in range(int(epochs)):
        order = torch.randperm(n, generator=generator)
        totals = {"action_mse": 0.0, "value_mse": 0.0}
        for start in range(0, n, int(batch_size)):
            idx = order[start : start + int(batch_size)]
            mean, value = _heads(policy, {k: v[idx] for k, v in obs.items()})
            action_mse = torch.mean((mean - actions[idx]) ** 2)
            value_mse = torch.mean((value - returns[idx]) ** 2)
            optimizer.zero_grad()
            (action_mse + value_mse).backward()
            optimizer.step()
            totals["action_mse"] += action_mse.item() * len(idx) / n
            totals["value_mse"] += value_mse.item() * len(idx) / n
    policy.set_training_mode(False)
    with torch.no_grad():
        squared = torch.zeros(actions.shape[1])
        for start in range(0, n, int(batch_size)):
            sl = slice(start, start + int(batch_size))
            mean, _ = _heads(policy, {k: v[sl] for k, v in obs.items()})
            squared += ((mean - actions[sl]) ** 2).sum(0)
    out: dict[str, Any] = {k: round(v, 6) for k, v in totals.items()}
    out["residual_rms"] = [round(float(v), 6) for v in torch.sqrt(squared / n)]
    return out


class ExpertAnchor(_callback_base()):
    """Keeps PPO's fine-tuning of a cloned policy near the expert: after each PPO update,
    ``steps`` Adam steps of the cloning loss (action MSE) on random batches of the
    demonstrations, at a learning rate that decays by ``decay`` per rollout, so the task's reward
    takes over as the anchor fades.

    This is the idea of the demonstration-augmented policy gradient (DAPG, Rajeswaran et al.,
    2018: a behaviour-cloning term beside the policy gradient, its weight decaying geometrically),
    as interleaved steps because SB3's PPO loss has no hook for a second term. Without it, PPO
    lost the cloned policy's successes on VT-Probe-v0 within about 12k env steps (README)."""

    def __init__(
        self,
        demos: Demonstrations,
        steps: int,
        learning_rate: float,
        decay: float,
        batch_size: int,
        seed: int,
    ):
        super().__init__()
        self.obs = {k: torch.as_tensor(v) for k, v in demos.obs.items()}
        self.actions = torch.as_tensor(demos.actions)
        self.steps, self.batch_size = int(steps), int(batch_size)
        self.learning_rate, self.decay = float(learning_rate), float(decay)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.optimizer: torch.optim.Optimizer | None = None

    def _on_step(self) -> bool:
        return True

    def rate(self) -> float:
        """The anchor's learning rate after the rollouts so far (a resumed run continues it)."""
        rollouts = self.model.num_timesteps // (self.model.n_steps * self.model.n_envs)
        return self.learning_rate * self.decay**rollouts

    def _on_rollout_start(self) -> None:  # after the previous PPO update (and before the first)
        policy = self.model.policy
        if self.optimizer is None:
            self.optimizer = torch.optim.Adam(_cloned_parameters(policy), lr=self.learning_rate)
        for group in self.optimizer.param_groups:
            group["lr"] = self.rate()
        policy.set_training_mode(True)
        for _ in range(self.steps):
            idx = torch.randint(len(self.actions), (self.batch_size,), generator=self.generator)
            mean, _ = _heads(policy, {k: v[idx] for k, v in self.obs.items()})
            loss = torch.mean((mean - self.actions[idx]) ** 2)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        policy.set_training_mode(False)


SAVE_EVERY = 50_000  # env steps between the checkpoints a cut-off run resumes from
RESUMED_SETTINGS = (  # what a continued run must share with the saved one
    "algo",
    "env_id",
    "env_kwargs",
    "seed",
    "objects",
    "actions",
    "ppo",
    "reward_weights",
)


def train(
    env_id: str,
    seed: int,
    steps: int,
    out: str | Path,
    workers: int = 2,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
    ppo: dict[str, Any] | None = None,
    reward_weights: dict[str, float] | None = None,
    bc: dict[str, Any] | None = None,
    actions: str = "full",
    objects: str = "default",
    save_every: int = SAVE_EVERY,
) -> Path:
    """Trains one PPO policy; returns the path of its ``model.zip`` (see the module docstring).

    ``ppo`` overrides entries of :data:`PPO_KWARGS`; ``reward_weights`` trains on the env's
    reward terms reweighted (:class:`TermWeights`); ``bc`` entries of :data:`BC_KWARGS` clone
    the expert first (:func:`behaviour_clone`); ``actions`` names the env action entries the
    policy commands (:data:`ACTION_SETS`); ``objects="train"`` gives worker ``i`` (and
    demonstration episode ``i``) the task's ``i``-th training object in turn (one worker per
    object at least), ``"default"`` the env's default object; all are recorded in the sidecar.

    Resumable: ``model.zip`` and its sidecar are saved every ``save_every`` env steps; a call
    whose ``out`` holds a policy trained with the same settings for fewer than ``steps``
    continues it (the curve appended, the state standardisation's moments restored) and one
    with other settings is refused."""
    ppo = checked_settings(ppo, PPO_KWARGS, "PPO")
    bc = checked_settings(bc, BC_KWARGS, "behaviour-cloning")
    dims = action_dims(actions)
    variants = training_objects(env_id) if objects == "train" else [{}]
    if objects not in OBJECT_CHOICES or len(variants) > workers:
        raise ValueError(
            f"objects={objects!r}: choose one of {', '.join(OBJECT_CHOICES)}; 'train' needs a "
            f"worker per training object ({len(variants)} for {env_id}, got {workers})"
        )
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "model.zip"
    env_kwargs = {**ENV_KWARGS, **(env_kwargs or {})}
    meta: dict[str, Any] = json.loads(
        json.dumps(
            {
                "algo": "PPO",
                "env_id": env_id,
                "env_kwargs": env_kwargs,
                "seed": seed,
                "objects": objects,
                "actions": actions,
                "ppo": ppo,
                "reward_weights": dict(reward_weights or {}),
            }
        )
    )
    previous = _previous_run(path, meta, bc)
    torch.set_num_threads(1)
    thunks = [
        _make_env(env_id, {**env_kwargs, **variants[i % len(variants)]}, reward_weights, actions)
        for i in range(workers)
    ]
    venv = SubprocVecEnv(thunks, start_method="forkserver") if workers > 1 else DummyVecEnv(thunks)
    venv = VecMonitor(venv, info_keywords=("is_success",))
    done = int(previous["steps"]) if previous else 0
    venv.seed(seed + done)  # a resumed run draws new episodes
    if previous:  # episodes after the last save are trained again: drop their rows
        kept = read_curve(out / "curve.csv")
        _write_curve(out / "curve.csv", kept[kept[:, 0] <= done])
    curve_file = open(out / "curve.csv", "a" if previous else "w", newline="")
    curve = csv.writer(curve_file)
    if not previous:
        curve.writerow(CURVE_COLUMNS)
    stats = RunningVectorStats()
    seconds = float(previous["train_seconds"]) if previous else 0.0
    t0 = time.perf_counter()

    def save() -> None:
        from vtbench.atomic import atomic_path

        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            model.save(f)
        meta.update(
            steps=int(model.num_timesteps),
            workers=workers,
            train_seconds=round(seconds + time.perf_counter() - t0, 1),
            state_stats=stats.moments(),
        )
        with atomic_path(path.with_suffix(".json")) as tmp:
            tmp.write_text(json.dumps(meta, indent=2) + "\n")

    class Progress(BaseCallback):
        """Appends each finished episode to ``curve.csv`` as it ends (a run can be watched) and
        saves the policy every ``save_every`` env steps."""

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    curve.writerow([self.num_timesteps, float(ep["r"]), float(info["is_success"])])
            curve_file.flush()
            if (
                self.num_timesteps // save_every
                > (self.num_timesteps - len(self.locals["infos"])) // save_every
            ):
                save()
            return True

    demos = None
    if previous:
        model = PPO.load(str(path), env=venv, device="cpu")
        meta["bc"] = previous["bc"]
        stats.restore(previous.get("state_stats"))
        if bc["anchor_steps"]:  # the same collection seeds: the same demonstrations
            demos = _demonstrations(env_id, env_kwargs, ppo, reward_weights, bc, dims, variants)
    else:
        model = PPO(
            "MultiInputPolicy",
            venv,
            seed=seed,
            device="cpu",
            policy_kwargs={
                "features_extractor_class": TactileExtractor,
                **{k: ppo[k] for k in POLICY_KEYS},
            },
            verbose=0,
            **{k: v for k, v in ppo.items() if k not in POLICY_KEYS + SETUP_KEYS},
        )
        if ppo["open_gripper"]:
            with torch.no_grad():
                model.policy.action_net.bias[dims.index(GRIPPER)] = 1.0
        meta["bc"] = dict(bc)
        if bc["episodes"] > 0:
            t_clone = time.perf_counter()
            demos = _demonstrations(env_id, env_kwargs, ppo, reward_weights, bc, dims, variants)
            meta["bc"].update(_clone(model, demos, bc, seed, ppo["normalize_state"]))
            meta["bc"]["seconds"] = round(time.perf_counter() - t_clone, 1)
    callbacks = [Progress()]
    if bc["anchor_steps"]:
        if demos is None:
            raise ValueError("an expert anchor (anchor_steps) needs demonstrations: set episodes")
        anchor = (bc[k] for k in ("anchor_steps", "anchor_learning_rate", "anchor_decay"))
        callbacks.append(ExpertAnchor(demos, *anchor, bc["batch_size"], seed))
    if ppo["normalize_state"] and not meta["bc"]["episodes"]:
        callbacks.append(stats)
    try:
        model.learn(
            total_timesteps=max(0, int(steps) - done),
            callback=callbacks,
            progress_bar=progress,
            reset_num_timesteps=not previous,
        )
    finally:
        curve_file.close()
    venv.close()
    save()
    return path


def _previous_run(path: Path, meta: dict[str, Any], bc: dict[str, Any]) -> dict | None:
    """The sidecar of a policy already in ``path`` with the same settings (None if none); a
    policy trained with other settings is refused, naming what differs."""
    sidecar_path = path.with_suffix(".json")
    if not (path.exists() and sidecar_path.exists()):
        return None
    previous = json.loads(sidecar_path.read_text())
    wanted = {**{k: meta[k] for k in RESUMED_SETTINGS}, "bc": bc}
    had = {
        **{k: previous.get(k) for k in RESUMED_SETTINGS},
        "bc": {k: previous.get("bc", {}).get(k) for k in bc},
    }
    differ = sorted(k for k in wanted if json.dumps(wanted[k]) != json.dumps(had[k]))
    if differ:
        raise ValueError(
            f"{path.parent} holds a policy trained with other {', '.join(differ)} "
            f"({', '.join(f'{k}: {had[k]}' for k in differ)}); choose another --out or remove it"
        )
    return previous


def _demonstrations(env_id, env_kwargs, ppo, reward_weights, bc, dims, variants) -> Demonstrations:
    """The expert's demonstrations for ``bc``, on the action entries ``dims`` the policy commands."""
    demos = expert_demonstrations(
        env_id, env_kwargs, bc["episodes"], ppo["gamma"], reward_weights, variants
    )
    return dataclasses.replace(demos, actions=demos.actions[:, list(dims)])


def _clone(model, demos: Demonstrations, bc, seed, standardise: bool) -> dict[str, Any]:
    """Behaviour cloning of a fresh policy on ``demos``; what the sidecar records. With
    ``standardise`` the state vector is standardised by the demonstrations' moments, kept fixed
    (running moments would shift the inputs under the cloned weights)."""
    if standardise:
        extractor = model.policy.features_extractor
        v = extractor.vector({k: torch.as_tensor(a) for k, a in demos.obs.items()})
        with torch.no_grad():
            extractor.vector_mean.copy_(v.mean(0))
            extractor.vector_std.copy_(v.std(0).clamp_min(MIN_VECTOR_STD))
    fit = behaviour_clone(
        model.policy, demos, bc["epochs"], bc["batch_size"], bc["learning_rate"], seed
    )
    if bc["fit_std"]:
        std = np.maximum(np.asarray(fit["residual_rms"]), float(bc["min_std"]))
        with torch.no_grad():
            model.policy.log_std.copy_(torch.as_tensor(np.log(std), dtype=torch.float32))
    return {
        "expert_successes": demos.successes,
        "expert_steps": len(demos.actions),
        **fit,
    }


def checked_settings(given: dict[str, Any] | None, defaults: dict[str, Any], what: str) -> dict:
    """``defaults`` overridden by ``given``; a key ``defaults`` lacks is refused with the valid ones."""
    unknown = sorted(set(given or {}) - set(defaults))
    if unknown:
        raise ValueError(f"unknown {what} settings {unknown}; valid: {', '.join(defaults)}")
    return {**defaults, **(given or {})}


CURVE_COLUMNS = ("env_steps", "return", "success")


def read_curve(path: Path) -> np.ndarray:
    if not Path(path).exists():
        return np.zeros((0, len(CURVE_COLUMNS)))
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return np.array([[float(r[k]) for k in CURVE_COLUMNS] for r in rows]).reshape(-1, 3)


def _write_curve(path: Path, rows: np.ndarray) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CURVE_COLUMNS)
        writer.writerows([[int(r[0]), float(r[1]), float(r[2])] for r in rows])


def binned(curve: np.ndarray, edges: np.ndarray, column: int) -> np.ndarray:
    """Mean of ``column`` over the episodes that ended in each bin of env steps (nan if none)."""
    idx = np.digitize(curve[:, 0], edges[1:-1])
    return np.array(
        [
            curve[idx == b, column].mean() if np.any(idx == b) else np.nan
            for b in range(len(edges) - 1)
        ]
    )


def plot(*run_dirs: str | Path, out: str | Path | None = None, bins: int = 20) -> Path:
    """A learning-curve PNG over the ``seed*/curve.csv`` of each run directory: success rate and
    return against env steps, mean and min-max over its seeds, one line per run (labelled by
    the directory's name). Written to ``out``, by default the only run's ``learning_curve.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {}
    for run_dir in map(Path, run_dirs):
        curves = [read_curve(p) for p in sorted(run_dir.glob("seed*/curve.csv"))]
        runs[run_dir] = [c for c in curves if len(c)]
        if not runs[run_dir]:
            raise FileNotFoundError(f"no finished episodes in {run_dir}/seed*/curve.csv")
    if out is None and len(runs) != 1:
        raise ValueError("several runs go to one figure: name it with --out PATH.png")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for colour, (run_dir, curves) in enumerate(runs.items()):
        edges = np.linspace(0.0, max(c[-1, 0] for c in curves), bins + 1)
        centres = 0.5 * (edges[1:] + edges[:-1])
        label = f"{run_dir.name} ({len(curves)} seed{'s' if len(curves) > 1 else ''})"
        for ax, column in ((axes[0], 2), (axes[1], 1)):
            per_seed = np.stack([binned(c, edges, column) for c in curves])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a bin no seed finished in: a gap
                mean = np.nanmean(per_seed, axis=0)
                low, high = np.nanmin(per_seed, axis=0), np.nanmax(per_seed, axis=0)
            ax.plot(centres, mean, color=f"C{colour}", label=label)
            ax.fill_between(centres, low, high, color=f"C{colour}", alpha=0.25)
    for ax, name in ((axes[0], "success rate"), (axes[1], "episode return")):
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:.0f}k")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("PPO training episodes: mean and min-max over seeds")
    fig.tight_layout()
    path = Path(out) if out is not None else next(iter(runs)) / "learning_curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- command line ----------------------------------------------------------------------------------
def add_commands(sub) -> None:
    rl = sub.add_parser("rl", help="train Stable-Baselines3 policies and plot learning curves")
    rl_sub = rl.add_subparsers(dest="rl_command", metavar="ACTION")
    rl_sub.required = True
    t = rl_sub.add_parser("train", help="PPO on one env, one policy per seed, then the curve")
    t.add_argument("--env", required=True, help="env id, e.g. VT-Probe-v0")
    t.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    t.add_argument("--steps", type=int, default=200_000, help="env steps per seed")
    t.add_argument("--workers", type=int, default=2, help="env worker processes")
    t.add_argument("--out", default=None, help="run directory (default runs/rl/<env>)")
    repeated = (  # flags given once per KEY=VALUE pair
        (
            "--env-kwarg",
            "KEY=VALUE",
            "an env kwarg (VALUE parsed as JSON if it can be), e.g. reward_mode=progress",
        ),
        (
            "--reward-weight",
            "TERM=W",
            "train on the reward terms reweighted, e.g. failure=0 (evaluation is unchanged)",
        ),
        ("--ppo", "KEY=VALUE", f"a PPO setting ({', '.join(PPO_KWARGS)}), e.g. log_std_init=-1"),
        (
            "--bc",
            "KEY=VALUE",
            f"clone the task's expert before PPO ({', '.join(BC_KWARGS)}), e.g. episodes=40",
        ),
    )
    for flag, metavar, text in repeated:
        t.add_argument(flag, action="append", default=[], metavar=metavar, help=text)
    t.add_argument(
        "--actions",
        default="full",
        choices=list(ACTION_SETS),
        help="the env action entries the policy commands (position_gripper: translation and "
        "gripper, no rotation)",
    )
    t.add_argument(
        "--objects",
        default="default",
        choices=OBJECT_CHOICES,
        help="train: the task's training objects in turn over the workers and demonstrations",
    )
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=cmd_train)
    p = rl_sub.add_parser("plot", help="the learning curves of one or more run directories")
    p.add_argument("run", nargs="+", help="run directories holding seed*/curve.csv")
    p.add_argument("--out", default=None, help="PNG path (default RUN/learning_curve.png)")
    p.set_defaults(func=cmd_plot)


def cmd_train(args) -> int:
    """Trains each seed in turn; a seed whose ``model.zip`` already holds ``--steps`` env steps
    is kept, so re-running the same command resumes a cut-off run at its first unfinished seed."""
    from vtbench.cli import cli_error, parse_key_values

    out = Path(args.out or Path("runs") / "rl" / args.env)
    try:
        env_kwargs = parse_key_values(args.env_kwarg, "--env-kwarg")
        ppo = parse_key_values(args.ppo, "--ppo")
        weights = parse_key_values(args.reward_weight, "--reward-weight")
        bc = parse_key_values(args.bc, "--bc")
        checked_settings(ppo, PPO_KWARGS, "PPO")
        checked_settings(bc, BC_KWARGS, "behaviour-cloning")
    except ValueError as e:
        return cli_error(str(e))
    for seed in [int(s) for s in args.seeds.split(",") if s]:
        sidecar = out / f"seed{seed}" / "model.json"
        if sidecar.exists() and json.loads(sidecar.read_text())["steps"] >= args.steps:
            print(f"kept {sidecar.with_suffix('.zip')} (finished)")
            continue
        path = train(
            args.env,
            seed,
            args.steps,
            out / f"seed{seed}",
            args.workers,
            env_kwargs=env_kwargs,
            progress=not args.no_progress,
            ppo=ppo,
            reward_weights=weights,
            bc=bc,
            actions=args.actions,
            objects=args.objects,
        )
        print(f"wrote {path}")
    print(f"wrote {plot(out)}")
    return 0


def cmd_plot(args) -> int:
    try:
        print(f"wrote {plot(*args.run, out=args.out)}")
    except ValueError as e:
        from vtbench.cli import cli_error

        return cli_error(str(e))
    return 0
