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
marker lattice beside an MLP over the proprioception and privileged state.
"""

from __future__ import annotations

import csv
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
}
POLICY_KEYS = ("log_std_init",)  # entries of PPO_KWARGS that go to the policy, not to PPO
SETUP_KEYS = ("open_gripper",)  # entries applied to the built model
GRIPPER = 6  # the action's gripper entry (absolute width target: -1 closed, +1 open)


def _extractor_base():
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    return BaseFeaturesExtractor


class TactileExtractor(_extractor_base()):
    """Per pad: two strided 3x3 convolutions over the (rows, cols, 3) marker field (mm) and a
    linear layer; proprioception and privileged state through an MLP; concatenated."""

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

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.pad_nets[k](obs[k].permute(0, 3, 1, 2)) for k in self.pads]
        vector = torch.cat([obs[k].flatten(1) for k in self.vector_keys], dim=1)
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


def _make_env(env_id: str, env_kwargs: dict[str, Any], weights: dict[str, float] | None = None):
    def thunk():
        import vtbench  # noqa: F401  (registers the ids in the worker)

        env = _drop_timestamps(gym.make(env_id, **env_kwargs))
        return TermWeights(env, weights) if weights else env

    return thunk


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
) -> Path:
    """Trains one PPO policy; returns the path of its ``model.zip`` (see the module docstring).

    ``ppo`` overrides entries of :data:`PPO_KWARGS`; ``reward_weights`` trains on the env's
    reward terms reweighted (:class:`TermWeights`); both are recorded in the sidecar."""
    ppo = {**PPO_KWARGS, **(ppo or {})}
    unknown = sorted(set(ppo) - set(PPO_KWARGS))
    if unknown:
        raise ValueError(f"unknown PPO settings {unknown}; valid: {', '.join(PPO_KWARGS)}")
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = {**ENV_KWARGS, **(env_kwargs or {})}
    torch.set_num_threads(1)
    thunks = [_make_env(env_id, env_kwargs, reward_weights) for _ in range(workers)]
    venv = SubprocVecEnv(thunks, start_method="forkserver") if workers > 1 else DummyVecEnv(thunks)
    venv = VecMonitor(venv, info_keywords=("is_success",))
    venv.seed(seed)
    curve_file = open(out / "curve.csv", "w", newline="")  # closed after learn()
    curve = csv.writer(curve_file)
    curve.writerow(["env_steps", "return", "success"])

    class Curve(BaseCallback):
        """Appends each finished episode to ``curve.csv`` as it ends, so a run can be watched."""

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    curve.writerow([self.num_timesteps, float(ep["r"]), float(info["is_success"])])
            curve_file.flush()
            return True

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
            model.policy.action_net.bias[GRIPPER] = 1.0
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=int(steps), callback=Curve(), progress_bar=progress)
    finally:
        curve_file.close()
    seconds = time.perf_counter() - t0
    venv.close()
    path = out / "model.zip"
    model.save(str(path))
    meta = {
        "algo": "PPO",
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "seed": seed,
        "steps": int(model.num_timesteps),
        "workers": workers,
        "train_seconds": round(seconds, 1),
        "ppo": ppo,
        "reward_weights": dict(reward_weights or {}),
    }
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    return path


def read_curve(path: Path) -> np.ndarray:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    keys = ("env_steps", "return", "success")
    return np.array([[float(r[k]) for k in keys] for r in rows]).reshape(-1, len(keys))


def binned(curve: np.ndarray, edges: np.ndarray, column: int) -> np.ndarray:
    """Mean of ``column`` over the episodes that ended in each bin of env steps (nan if none)."""
    idx = np.digitize(curve[:, 0], edges[1:-1])
    return np.array(
        [
            curve[idx == b, column].mean() if np.any(idx == b) else np.nan
            for b in range(len(edges) - 1)
        ]
    )


def plot(run_dir: str | Path, bins: int = 20) -> Path:
    """``learning_curve.png`` over the ``seed*/curve.csv`` of a run directory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    curves = [read_curve(p) for p in sorted(run_dir.glob("seed*/curve.csv"))]
    curves = [c for c in curves if len(c)]
    if not curves:
        raise FileNotFoundError(f"no finished episodes in {run_dir}/seed*/curve.csv")
    edges = np.linspace(0.0, max(c[-1, 0] for c in curves), bins + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, column, label in ((axes[0], 2, "success rate"), (axes[1], 1, "episode return")):
        per_seed = np.stack([binned(c, edges, column) for c in curves])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a bin no seed finished in: a gap
            ax.plot(centres, np.nanmean(per_seed, axis=0), color="C0")
            ax.fill_between(
                centres, np.nanmin(per_seed, axis=0), np.nanmax(per_seed, axis=0), alpha=0.25
            )
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"PPO on {run_dir.name}: mean and min-max over {len(curves)} seed(s)")
    fig.tight_layout()
    path = run_dir / "learning_curve.png"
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
    t.add_argument(
        "--env-kwarg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an env kwarg (VALUE parsed as JSON if it can be), e.g. reward_mode=progress",
    )
    t.add_argument(
        "--reward-weight",
        action="append",
        default=[],
        metavar="TERM=W",
        help="train on the reward terms reweighted, e.g. failure=0 (evaluation is unchanged)",
    )
    t.add_argument(
        "--ppo",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"a PPO setting ({', '.join(PPO_KWARGS)}), e.g. log_std_init=-1",
    )
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=cmd_train)
    p = rl_sub.add_parser("plot", help="learning_curve.png of a run directory")
    p.add_argument("run", help="run directory holding seed*/curve.csv")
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
        unknown = sorted(set(ppo) - set(PPO_KWARGS))
        if unknown:
            raise ValueError(f"unknown PPO settings {unknown}; valid: {', '.join(PPO_KWARGS)}")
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
        )
        print(f"wrote {path}")
    print(f"wrote {plot(out)}")
    return 0


def cmd_plot(args) -> int:
    print(f"wrote {plot(args.run)}")
    return 0
