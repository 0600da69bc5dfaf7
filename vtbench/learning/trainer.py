"""The one trainer of learned models: seeded, resumable, with a held-out error beside a reference.

:class:`Trainer` optimises any module that has ``loss(batch, generator)`` (a tensor, or a dict
whose ``"loss"`` is the one to minimise) on any dataset of samples (a
:class:`vtbench.data.torch_dataset.WindowDataset` for policies; a dataset with its own
``collate(samples)`` batches itself), and keeps an EMA of its weights, which is what it saves
for inference. What it measures on held-out samples is a :class:`HeldOutMetric`; the default,
:class:`ActionError`, is a policy's open-loop action error and needs the module's
``sample(batch, generator)``. What it writes under ``out``:

* ``state.pt``: the resumable state (weights, EMA, optimiser, scheduler, loss history), every
  ``checkpoint_every`` steps and when SIGINT / SIGTERM arrives; ``model.pt``: the EMA model as a
  model checkpoint (:func:`vtbench.agents.checkpoint.save_model_checkpoint`, float16 by default),
  written with it. Both atomically, with sha256 sidecars, so a kill loses at most the last
  interval;
* ``loss.csv`` / ``loss.png``: the training loss per step (and its running mean), with a column
  for every other entry of a dict loss (an auxiliary term's value, unweighted);
* ``eval.csv``: every ``eval_every`` steps, the metric of the EMA model on held-out samples, per
  dimension, beside the reference it should fall clearly below. For :class:`ActionError`: the
  RMSE of the first action of the sampled chunk against the demonstrated one, in the env's action
  units, beside that dimension's standard deviation in the training data, which is the RMSE of
  always predicting the mean. A policy whose x / y error is not clearly below that spread has not
  learned to use its observations: look there before spending an evaluation.

Determinism: batch ``s`` is drawn from ``numpy.random.default_rng([seed, s])`` and its noise,
diffusion steps and crops from a ``torch.Generator`` seeded with ``(seed, s)``, so the run is a
pure function of the seed on one thread, and a resumed run continues with exactly the batches an
uninterrupted one would have drawn.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from vtbench.agents.checkpoint import (
    TrainingContext,
    load_checkpoint,
    save_checkpoint,
    save_model_checkpoint,
)
from vtbench.data.torch_dataset import GRIPPER_WIDTH_KEY
from vtbench.learning.config import EMAConfig, OptimConfig, config_to_dict
from vtbench.learning.ema import EMA
from vtbench.learning.optim import build_optimizer, build_scheduler

STATE_NAME = "state.pt"
MODEL_NAME = "model.pt"


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings of one training run (the defaults fit 45 minutes on one core)."""

    steps: int = 6000
    batch_size: int = 64
    seed: int = 0
    checkpoint_every: int = 250
    eval_every: int = 1000
    eval_windows: int = 128
    threads: int = 1
    storage_dtype: str = "float16"
    # The stream the policy learns to output: the executed "action", or the expert's own label
    # "expert_action" of a DART set (vtbench.data.collect), recorded beside the noisy execution.
    action_key: str = "action"
    optim: OptimConfig = OptimConfig(total_steps=6000)
    ema: EMAConfig = EMAConfig()


def run_config(config: TrainConfig, steps: int | None = None) -> TrainConfig:
    """``config`` with ``steps`` when given (a ``--steps`` override), and torch set to its
    threads now, so that the data a run prepares before training is built on them too."""
    if steps is not None:
        config = dataclasses.replace(config, steps=int(steps))
    torch.set_num_threads(config.threads)
    return config


def step_generator(seed: int, step: int) -> torch.Generator:
    """The torch generator of optimisation step ``step`` (noise, diffusion steps, crops)."""
    return torch.Generator().manual_seed(int(seed) * 1_000_003 + int(step))


def collate(dataset, indices):
    """The batch of samples ``indices``: the dataset's own ``collate`` if it has one (samples of
    different shapes, e.g. tactile clips of several sensors' lattices), else torch's default."""
    samples = [dataset[int(i)] for i in indices]
    own = getattr(dataset, "collate", None)
    return own(samples) if own is not None else torch.utils.data.default_collate(samples)


def batch_indices(seed: int, step: int, n: int, batch_size: int) -> np.ndarray:
    return np.random.default_rng([int(seed), int(step)]).integers(0, n, batch_size)


class Trainer:
    """Trains ``policy`` on ``train_set``; see the module docstring for what it writes."""

    def __init__(
        self,
        policy: nn.Module,
        train_set,
        val_set,
        config: TrainConfig,
        out: str | Path,
        context: TrainingContext,
        configs: dict[str, Any],
        extra: dict[str, Any] | None = None,
        progress: bool = True,
        metric: HeldOutMetric | None = None,
    ):
        if config.optim.total_steps != config.steps:
            config = dataclasses.replace(
                config, optim=dataclasses.replace(config.optim, total_steps=config.steps)
            )
        self.config = config
        self.policy = policy
        self.train_set, self.val_set = train_set, val_set
        self.out = Path(out)
        self.context = context
        self.configs = {**configs, "train": config}
        self.extra = dict(extra or {})
        self.progress = progress
        self.optimizer = build_optimizer([policy], config.optim)
        self.scheduler = build_scheduler(self.optimizer, config.optim)
        self.ema = EMA(policy, config.ema)
        self.step = 0
        self.losses: list[float] = []
        # The other entries of a dict loss (e.g. an auxiliary term), per step.
        self.loss_terms: dict[str, list[float]] = {}
        self.evals: list[dict[str, Any]] = []
        self.seconds = 0.0
        self.metric = metric if metric is not None else ActionError(train_set)
        self.eval_indices = eval_indices(config, len(val_set))

    # -- state -------------------------------------------------------------------------------
    def save(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        state = {
            "policy": self.policy.state_dict(),
            "ema": self.ema.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
        }
        meta = {
            "step": self.step,
            "ema_steps": self.ema.steps,
            "losses": self.losses,
            "loss_terms": self.loss_terms,
            "evals": self.evals,
            "seconds": self.seconds,
            "config": config_to_dict(self.config),
        }
        save_checkpoint(self.out / STATE_NAME, state, meta)
        self.save_model()
        self.write_curves()

    def save_model(self) -> str:
        extra = {
            **self.extra,
            "step": self.step,
            "train_seconds": round(self.seconds, 1),
            "final_loss": float(np.mean(self.losses[-100:])) if self.losses else None,
            "eval": self.evals[-1] if self.evals else None,
        }
        return save_model_checkpoint(
            self.out / MODEL_NAME,
            self.ema.model.state_dict(),
            configs=self.configs,
            normalizer=getattr(self.train_set, "stats", None) or {},
            context=self.context,
            extra=extra,
            storage_dtype=self.config.storage_dtype,
        )

    def resume(self) -> bool:
        """Loads ``state.pt`` if there is one; returns whether it did."""
        path = self.out / STATE_NAME
        if not path.exists():
            return False
        state, meta = load_checkpoint(path)
        # A field added after the run was saved compares as its default.
        saved = {**config_to_dict(type(self.config)()), **meta["config"]}
        now = config_to_dict(self.config)
        changed = sorted(k for k in now if k not in ("steps", "optim") and saved.get(k) != now[k])
        if changed:
            raise ValueError(
                f"{path} was written with other training settings ({', '.join(changed)}); "
                f"resume with the original settings or train into another --out"
            )
        self.policy.load_state_dict(state["policy"])
        self.ema.model.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.step, self.ema.steps = int(meta["step"]), int(meta["ema_steps"])
        self.losses, self.evals = list(meta["losses"]), list(meta["evals"])
        self.loss_terms = {k: list(v) for k, v in meta.get("loss_terms", {}).items()}
        self.seconds = float(meta["seconds"])
        return True

    # -- the loop ----------------------------------------------------------------------------
    STEP_PHASES = ("data", "forward", "backward", "optimizer", "ema")

    def train_step(self, timings: dict[str, list[float]] | None = None) -> float:
        """One optimisation step; ``timings`` (a profile) gets the ms of each of
        :attr:`STEP_PHASES` appended."""
        cfg = self.config
        marks = [time.perf_counter()] if timings is not None else None

        def mark():
            if marks is not None:
                marks.append(time.perf_counter())

        idx = batch_indices(cfg.seed, self.step, len(self.train_set), cfg.batch_size)
        batch = collate(self.train_set, idx)
        mark()
        self.policy.train()
        loss = self.policy.loss(batch, step_generator(cfg.seed, self.step))
        if isinstance(loss, dict):
            for key, term in loss.items():
                if key != "loss":
                    self.loss_terms.setdefault(key, []).append(float(term.detach()))
            loss = loss["loss"]
        mark()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        mark()
        self.optimizer.step()
        self.scheduler.step()
        mark()
        self.ema.update(self.policy)
        mark()
        if marks is not None:
            for name, a, b in zip(self.STEP_PHASES, marks[:-1], marks[1:], strict=True):
                timings.setdefault(name, []).append((b - a) * 1e3)
        self.step += 1
        value = float(loss.detach())
        self.losses.append(value)
        return value

    def run(self, resume: bool = False) -> dict[str, Any]:
        """Trains to ``config.steps`` (continuing ``state.pt`` with ``resume``); returns a summary."""
        from vtbench.workers import interrupt_on_signals

        torch.set_num_threads(self.config.threads)
        if resume and self.resume():
            print(f"resumed {self.out / STATE_NAME} at step {self.step}", file=sys.stderr)
        elif (self.out / STATE_NAME).exists():
            raise FileExistsError(
                f"{self.out} already holds a training run ({STATE_NAME}); pass --resume to "
                f"continue it or choose another --out"
            )
        cfg = self.config
        bar = self._bar()
        t_last, s_last = time.perf_counter(), self.step
        try:
            with interrupt_on_signals():
                try:
                    while self.step < cfg.steps:
                        t0 = time.perf_counter()
                        self.train_step()
                        self.seconds += time.perf_counter() - t0
                        if self.step % cfg.eval_every == 0 or self.step == cfg.steps:
                            self.evaluate()
                        if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                            self.save()
                        if bar is not None:
                            now = time.perf_counter()
                            rate = (self.step - s_last) / max(now - t_last, 1e-9)
                            bar.update(1)
                            bar.set_postfix(
                                loss=f"{np.mean(self.losses[-50:]):.4f}",
                                steps_s=f"{rate:.2f}",
                                refresh=False,
                            )
                            if now - t_last > 10:
                                t_last, s_last = now, self.step
                except KeyboardInterrupt:
                    self.save()
                    print(
                        f"training interrupted at step {self.step}: state saved to "
                        f"{self.out / STATE_NAME}; run the same command with --resume to continue",
                        file=sys.stderr,
                    )
                    raise
        finally:
            if bar is not None:
                bar.close()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "steps": self.step,
            "train_seconds": round(self.seconds, 1),
            "steps_per_second": round(self.step / self.seconds, 3) if self.seconds else None,
            "final_loss": float(np.mean(self.losses[-100:])) if self.losses else None,
            **({"final_loss_terms": self._final_terms()} if self.loss_terms else {}),
            "eval": self.evals[-1] if self.evals else None,
            "model": str(self.out / MODEL_NAME),
        }

    def _final_terms(self) -> dict[str, float]:
        return {k: float(np.mean(v[-100:])) for k, v in self.loss_terms.items()}

    # -- held-out error ----------------------------------------------------------------------
    def evaluate(self) -> dict[str, Any]:
        """The metric of the EMA model on the held-out samples (one row of ``eval.csv``)."""
        m = self.metric
        value, reference = m(self.ema.model, self.val_set, self.eval_indices, self.config.seed)
        row = {
            "step": self.step,
            m.value_key: np.asarray(value).round(6).tolist(),
            m.reference_key: np.asarray(reference).round(6).tolist(),
            "windows": len(self.eval_indices),
        }
        self.evals.append(row)
        return row

    # -- outputs -----------------------------------------------------------------------------
    def write_curves(self) -> None:
        from vtbench.atomic import write_bytes_atomic

        terms = list(self.loss_terms.values())
        lines = [",".join(["step", "loss", *self.loss_terms])] + [
            ",".join([str(i + 1), *(f"{t[i]:.6g}" for t in (self.losses, *terms))])
            for i in range(len(self.losses))
        ]
        write_bytes_atomic(self.out / "loss.csv", ("\n".join(lines) + "\n").encode())
        m = self.metric
        rows = [f"step,dim,{m.value_key},{m.reference_key}"]
        for e in self.evals:
            pairs = zip(e[m.value_key], e[m.reference_key], strict=True)
            for d, (r, s) in enumerate(pairs):
                name = m.names[d] if d < len(m.names) else d
                rows.append(f"{e['step']},{name},{r:.6g},{s:.6g}")
        write_bytes_atomic(self.out / "eval.csv", ("\n".join(rows) + "\n").encode())
        write_bytes_atomic(
            self.out / "train.json", (json.dumps(self.summary(), indent=2) + "\n").encode()
        )
        plot_curves(self.losses, self.evals, self.out / "loss.png", m)

    def _bar(self):
        if not self.progress:
            return None
        from tqdm import tqdm

        return tqdm(
            total=self.config.steps,
            initial=self.step,
            unit="step",
            desc=f"train {self.out.name}",
            dynamic_ncols=True,
            file=sys.stderr,
        )


ACTION_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")


class HeldOutMetric:
    """What the trainer measures on held-out samples every ``eval_every`` steps: per dimension
    (``names``), a value (``value_key``) beside the reference it should fall clearly below
    (``reference_key``: the error of a trivial predictor). Subclasses implement ``__call__``."""

    value_key = "value"
    reference_key = "reference"
    names: tuple[str, ...] = ()
    title = "held-out value / reference"

    def __call__(self, model, dataset, indices, seed: int) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class ActionError(HeldOutMetric):
    """A policy's open-loop error: the RMSE of its first sampled action per dimension (env
    units) beside that dimension's spread in the training data (see the module docstring)."""

    value_key = "rmse"
    reference_key = "spread"
    names = ACTION_NAMES
    title = "held-out RMSE / data spread"

    def __init__(self, train_set):
        self.spread = action_spread(train_set)

    def __call__(self, model, dataset, indices, seed: int) -> tuple[np.ndarray, np.ndarray]:
        return held_out_rmse(model, dataset, indices, seed), self.spread


def eval_indices(config: TrainConfig, n: int) -> np.ndarray:
    """The held-out windows the open-loop error is measured on (fixed by the seed)."""
    rng = np.random.default_rng([config.seed, 0xE7A1])
    return np.sort(rng.choice(n, min(config.eval_windows, n), replace=False))


@torch.no_grad()
def held_out_rmse(policy, dataset, indices, seed: int, steps: int | None = None) -> np.ndarray:
    """Per-dimension RMSE (env action units) of the first sampled action of each window's chunk
    against the demonstrated one; the sampling noise is fixed by ``seed``."""
    policy.eval()
    norm = dataset.normalizer
    errors = []
    for start in range(0, len(indices), 64):
        batch = collate(dataset, indices[start : start + 64])
        gen = torch.Generator().manual_seed(int(seed) + start)
        pred = policy.sample(batch, gen, steps)
        width = batch[GRIPPER_WIDTH_KEY].numpy()
        pred_raw = norm.unnormalize_action(pred[:, 0].numpy(), width)
        true_raw = norm.unnormalize_action(batch["action"][:, 0].numpy(), width)
        errors.append(pred_raw - true_raw)
    err = np.concatenate(errors)
    return np.sqrt((err**2).mean(0))


def action_spread(dataset) -> np.ndarray:
    """Standard deviation of every action dimension over the dataset's episodes (raw units), of
    the stream the policy learns (``dataset.action_key``: a DART set's label, not the noisy
    executed action)."""
    key = getattr(dataset, "action_key", "action")
    actions = np.concatenate([ep.streams[key].data for ep in dataset.episodes])
    return actions.astype(np.float64).std(0)


def plot_curves(losses: list[float], evals: list[dict], path: Path, metric: HeldOutMetric) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vtbench.atomic import atomic_path

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ax = axes[0]
    if losses:
        x = np.arange(1, len(losses) + 1)
        ax.plot(x, losses, lw=0.4, alpha=0.4, label="loss")
        k = min(100, len(losses))
        smooth = np.convolve(losses, np.ones(k) / k, mode="valid")
        ax.plot(x[k - 1 :], smooth, lw=1.5, label=f"mean of {k}")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("step")
    ax.set_title("training loss")
    ax = axes[1]
    if evals:
        value, ref = metric.value_key, metric.reference_key
        steps = [e["step"] for e in evals]
        ratio = np.array([np.array(e[value]) / np.maximum(e[ref], 1e-9) for e in evals])
        for d in range(ratio.shape[1]):
            if evals[-1][ref][d] > 1e-9:
                name = metric.names[d] if d < len(metric.names) else str(d)
                ax.plot(steps, ratio[:, d], marker="o", ms=3, label=name)
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.legend(fontsize=7, ncol=2)
    ax.set_xlabel("step")
    ax.set_title(metric.title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
