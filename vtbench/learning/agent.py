"""A chunked agent that runs trained :class:`DiffusionPolicy` checkpoints, one per task family.

An agent folder (``baselines/dp``, ``baselines/dp_tactile``, ...) subclasses
:class:`DiffusionPolicyAgent` with its name, its :class:`DiffusionPolicyConfig` and
:class:`TrainConfig`, and ``AGENT = ThatClass``; this module does the rest:

* **running**: the ``checkpoint`` option is one model checkpoint or a directory of them named
  ``<family>.pt`` (default: the folder's committed ``checkpoints/``). Every file is verified and
  loaded at construction; at reset the family's model is picked and checked against the episode's
  sensor, embodiment and image size (:func:`vtbench.agents.checkpoint.check_compatible`, which
  names both values when they differ). Every 4 control steps (15 Hz) :meth:`plan` turns the
  observation window into the training inputs (:func:`window_to_batch`, the dataset's
  normalisation), samples a chunk of 6 actions by DDIM from noise seeded by (episode seed, plan
  index), and un-normalises it; :class:`ChunkedAgent` interpolates it to 60 Hz;
* **training**: :meth:`DiffusionPolicyAgent.train` builds the train / held-out window datasets of
  one family's demonstration set, the policy (fitting its PCA tactile encoders on the training
  frames), and runs :class:`vtbench.learning.trainer.Trainer`; ``vtbench train`` calls it.

Torch runs on one thread per process (evaluation workers are processes).
"""

from __future__ import annotations

import copy
import hashlib
import json
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from vtbench.agents.checkpoint import (
    CheckpointError,
    CheckpointMismatchError,
    TrainingContext,
    check_compatible,
    load_model_checkpoint,
)
from vtbench.agents.runtime import ChunkedAgent
from vtbench.learning.config import config_from_dict, with_overrides
from vtbench.learning.policy import (
    PCA_FIT_FRAMES,
    DiffusionPolicy,
    DiffusionPolicyConfig,
    ObservationShapes,
    planning_width,
    window_to_batch,
)
from vtbench.learning.trainer import MODEL_NAME, TrainConfig, Trainer

CHECKPOINT_SUFFIX = ".pt"
# A checkpoint's extra entry: the seconds of the stages trained before the one that wrote it
# (OmniVTA's AFP before its reflex, RDP's tokenizer before its policy).
EARLIER_STAGES_SECONDS = "earlier_stages_seconds"


def total_train_seconds(extra: dict) -> float | None:
    """Training time of every stage that made a checkpoint (its ``extra``), or None."""
    own = extra.get("train_seconds")
    return None if own is None else float(own) + float(extra.get(EARLIER_STAGES_SECONDS, 0.0))


TACTILE_INPUTS = ("observed", "mean")


class LoadedPolicy:
    """One checkpoint's policy (EMA weights, eval mode), normaliser and training context.

    ``policy_class`` is the module the checkpoint holds (:class:`DiffusionPolicy`, or another
    policy built as ``policy_class(config, shapes)`` from its ``config_class``) whose config has
    an ``observation`` (:class:`ObservationConfig`)."""

    def __init__(self, path: Path, policy_class: type = DiffusionPolicy):
        from vtbench.data.torch_dataset import Normalizer

        self.checkpoint = load_model_checkpoint(path)
        configs = self.checkpoint.configs
        try:
            policy = copy.deepcopy(configs["policy"])
            obs = policy.get("observation", policy.get("policy", {}).get("observation"))
            if obs is not None:
                # Checkpoints written before observations were mapped linearly clipped them,
                # and those written before relative gripper commands read absolute ones.
                obs.setdefault("clip_observations", "observation" in policy)
                obs.setdefault("relative_gripper", False)
            self.config = config_from_dict(policy_class.config_class, policy)
            self.shapes = config_from_dict(ObservationShapes, configs["shapes"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(
                f"checkpoint {path} is not a {policy_class.__name__} checkpoint: {exc!r}"
            ) from exc
        self.policy = policy_class(self.config, self.shapes)
        self.policy.load_state_dict(self.checkpoint.state_dict)
        self.policy.eval().requires_grad_(False)
        obs = self.config.observation
        self.normalizer = Normalizer(
            self.checkpoint.normalizer, obs.clip_observations, obs.relative_gripper
        )
        self.state_columns = self.shapes.object_state_columns
        if self.config.observation.object_state:
            self._check_state_layout(path)

    def _check_state_layout(self, path: Path) -> None:
        """The object state is read by column; the task's layout today must give the columns the
        model was trained on, or the model would read other fields without a word."""
        from vtbench.core.registry import get_task

        families = self.context.family
        for fam in families if isinstance(families, tuple) else (families,):
            cols = get_task(fam).privileged_layout.columns(self.shapes.object_state_fields)
            if cols != tuple(self.state_columns):
                raise CheckpointMismatchError(
                    f"checkpoint {path} reads the object state {self.shapes.object_state_fields} "
                    f"at privileged columns {list(self.state_columns)}; task {fam!r}'s layout "
                    f"puts them at {list(cols)}: retrain it on the current layout"
                )

    @property
    def context(self) -> TrainingContext:
        return self.checkpoint.context


@dataclass(frozen=True)
class TrainingRun:
    """What one training run of one family is built from (:meth:`DiffusionPolicyAgent.train`)."""

    policy: Any  # the policy's config, overrides applied
    train: TrainConfig
    train_set: Any  # WindowDataset
    val_set: Any
    shapes: ObservationShapes
    context: TrainingContext
    extra: dict[str, Any]
    overrides: dict[str, Any]


def checkpoint_files(checkpoint: str | Path) -> list[Path]:
    path = Path(checkpoint)
    if path.is_dir():
        files = sorted(path.glob(f"*{CHECKPOINT_SUFFIX}"))
        if not files:
            raise FileNotFoundError(f"no *{CHECKPOINT_SUFFIX} checkpoints in {path}")
        return files
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    return [path]


class DiffusionPolicyAgent(ChunkedAgent):
    """Base of the diffusion-policy agents; see the module docstring."""

    name: ClassVar[str] = ""
    policy_config: ClassVar[DiffusionPolicyConfig] = DiffusionPolicyConfig()
    train_config: ClassVar[TrainConfig] = TrainConfig()
    checkpoint_dir: ClassVar[Path | None] = None  # the agent folder's committed checkpoints
    # The module its checkpoints hold, built as policy_class(policy_config, shapes).
    policy_class: ClassVar[type] = DiffusionPolicy
    # The config sections ``overrides`` may address (``--set <section>.<field>=...``).
    config_sections: ClassVar[tuple[str, ...]] = ("policy", "train")
    # Per-family recipe settings, as ``--set`` paths and values (a ``--set`` of the same path
    # wins): the settings an agent's authors chose for one family on the tuning protocol.
    family_settings: ClassVar[dict[str, dict[str, Any]]] = {}
    inference_steps: ClassVar[int | None] = None  # DDIM steps at run time (None: the checkpoint's)
    # Whether its tactile encoder reads any sensor's lattice (an implicit decoder's does); PCA and
    # lattice convolutions do not, so a transfer-sensor evaluation of them is refused.
    reads_other_lattices: ClassVar[bool] = False
    # Reads state a real robot does not have (the task's object state): a reference row, marked
    # as such on the leaderboard, like the expert.
    privileged_reference: ClassVar[bool] = False

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        inference_steps: int | None = None,
        tactile: str = "observed",
    ):
        obs = self.policy_config.observation
        super().__init__(
            chunk_hz=15.0,
            replan_every=4,
            visual_frames=obs.visual_frames,
            tactile_frames=obs.tactile_frames,
            proprio_samples=obs.proprio_samples,
        )
        torch.set_num_threads(1)
        source = checkpoint if checkpoint is not None else self.checkpoint_dir
        if source is None:
            raise ValueError(f"agent {self.name!r} needs a checkpoint (file or directory)")
        if checkpoint is None and not any(Path(source).glob(f"*{CHECKPOINT_SUFFIX}")):
            raise FileNotFoundError(
                f"agent {self.name!r} has no trained checkpoints in {source} yet; train one per "
                f"task family with: vtbench train --agent {self.name} --task FAMILY --install"
            )
        self.checkpoint_given = checkpoint
        self.checkpoint_source = Path(source)
        self.models: dict[str, LoadedPolicy] = {}
        for path in checkpoint_files(self.checkpoint_source):
            loaded = LoadedPolicy(path, self.policy_class)
            families = loaded.context.family
            for fam in families if isinstance(families, tuple) else (families,):
                self.models.setdefault(fam, loaded)
        sizes = {m.shapes.image_size for m in self.models.values()}
        if len(sizes) > 1:
            raise CheckpointError(
                f"the checkpoints in {self.checkpoint_source} were trained on different image "
                f"sizes {sorted(sizes)}; an agent runs one camera size"
            )
        keys = dict.fromkeys(k for m in self.models.values() for k in m.config.observation.keys)
        self.features = tuple(keys)
        # No camera key: the env need not render (the state-oracle agents); a point cloud needs
        # the depth camera, which only obs_mode "all" renders.
        images = any(m.config.observation.visual_keys for m in self.models.values())
        depth = any(m.config.observation.point_cloud_key for m in self.models.values())
        self.env_kwargs = {
            "obs_mode": "all" if depth else "rgb_tactile" if images else "tactile",
            "image_size": sizes.pop(),
        }
        if "privileged" in keys:
            self.env_kwargs["privileged"] = True
        if inference_steps is not None:
            self.inference_steps = int(inference_steps)
        # Diagnostic option: "mean" holds the tactile features at their training mean at run
        # time, which separates "uses the input" from "is misled by it".
        if tactile not in TACTILE_INPUTS:
            from vtbench.core.errors import unknown_name

            raise unknown_name("tactile input", tactile, TACTILE_INPUTS)
        for m in self.models.values():
            m.policy.encoder.hold_tactile_at_mean(tactile == "mean")
        self.active: LoadedPolicy | None = None

    @property
    def default_checkpoint(self) -> Path | None:
        """The checkpoints run when none is given (the runner records their sha256)."""
        return self.checkpoint_source if self.checkpoint_given is None else None

    def training_provenance(self) -> dict[str, Any]:
        """Per family: the checkpoint file's name and sha256, and what trained it."""
        out = {}
        for fam, m in sorted(self.models.items()):
            ck = m.checkpoint
            out[fam] = {
                "file": ck.path.name,
                "sha256": ck.sha256,
                "dataset_sha256": ck.context.dataset_hash,
                "recipe": ck.extra.get("recipe"),
                "commit": ck.commit,
                "steps": ck.extra.get("step"),
                "train_seconds": total_train_seconds(ck.extra),
            }
        return out

    def on_reset(self, spec, seed: int) -> None:
        kw = spec.env_kwargs
        family = kw.get("task")
        if family not in self.models:
            raise CheckpointMismatchError(
                f"agent {self.name!r} has no checkpoint for task family {family!r} in "
                f"{self.checkpoint_source} (it has {', '.join(sorted(self.models))}); train one "
                f"with: vtbench train --agent {self.name} --task {family}"
            )
        self.active = self.models[family]
        transfer = set(spec.extra.get("transfer", ()))
        if "sensor" in transfer:
            self._check_lattice(kw.get("sensor"))
        check_compatible(
            self.active.checkpoint,
            family=family,
            sensor=None if "sensor" in transfer else kw.get("sensor"),
            embodiment=None if "embodiment" in transfer else kw.get("embodiment"),
            image_size=kw.get("image_size"),
        )

    def _check_lattice(self, sensor: str) -> None:
        """A transfer protocol may change the sensor; a model that reads tactile fields may not
        silently be fed another sensor's marker lattice (PCA bases and conv filters are fitted to
        one lattice's markers), unless its agent declares ``reads_other_lattices``."""
        m = self.active
        trained = m.context.sensor
        if not self.reads_tactile_fields(m) or self.reads_other_lattices:
            return
        if m.context.allows("sensor", sensor):
            return
        from vtbench.sensors.specs import get_sensor

        def lattice(name):
            spec = get_sensor(name)
            return f"{name}'s {spec.rows}x{spec.cols} marker lattice"

        raise CheckpointMismatchError(
            f"checkpoint {m.checkpoint.path} reads tactile fields on "
            f"{lattice(trained) if isinstance(trained, str) else trained}; this transfer "
            f"evaluation would feed it {lattice(sensor)}. Agent {self.name!r} cannot read another "
            f"lattice (an agent whose tactile encoder can sets reads_other_lattices = True); its "
            f"vision-only counterpart, or a model trained on {sensor}, can run here"
        )

    def reads_tactile_fields(self, model: LoadedPolicy) -> bool:
        """Whether ``model`` reads the sensor's marker fields (its tactile observation keys; an
        agent that encodes the fields itself says so by overriding this)."""
        return bool(model.config.observation.tactile_keys)

    def plan(self, window: dict[str, np.ndarray]) -> np.ndarray:
        m = self.active
        batch = window_to_batch(window, m.config.observation, m.normalizer, m.state_columns)
        gen = torch.Generator().manual_seed(int(self.seed) * 10_007 + self.plans)
        chunk = m.policy.sample(batch, gen, self.inference_steps)[0].numpy()
        width = planning_width(window, m.config.observation)
        return m.normalizer.unnormalize_action(chunk, width).astype(np.float64)

    # -- training --------------------------------------------------------------------------------
    @classmethod
    def train(
        cls,
        family: str,
        data: str | Path,
        out: str | Path,
        steps: int | None = None,
        resume: bool = False,
        seed: int | None = None,
        install: bool = False,
        progress: bool = True,
        overrides: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Trains this agent's policy on one family's demonstration set (see the module doc).

        ``overrides`` maps dotted config paths to values, ``policy.<field>...`` for the
        policy's config and ``train.<field>...`` for the :class:`TrainConfig` (e.g.
        ``{"train.optim.lr": 1e-4, "policy.image.blocks": [1, 1, 1, 1]}``): ablations without
        editing the agent folder; the checkpoint records the configs used.
        """
        run = cls.prepare_training(family, data, steps, seed, overrides)
        policy = cls.build_policy(run)
        summary = cls.fit(run, policy, Path(out), resume, progress)
        if install:
            summary["installed"] = str(cls.install(Path(out) / MODEL_NAME, family))
        return summary

    @classmethod
    def prepare_training(
        cls,
        family: str,
        data: str | Path,
        steps: int | None = None,
        seed: int | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> TrainingRun:
        """The configs (overrides applied), train / held-out windows, shapes and context of a run."""
        import dataclasses

        from vtbench.data import store
        from vtbench.data.torch_dataset import WindowDataset, dataset_files

        data = Path(data)
        meta = store.load_dataset_meta(data)
        if not meta:
            raise FileNotFoundError(
                f"{data} is not a vtbench dataset (no dataset.json); build the standard sets "
                f"with: vtbench data build --families {family}"
            )
        if meta.get("task") != family:
            raise ValueError(f"{data} holds {meta.get('task')!r} demonstrations, not {family!r}")
        overrides = {**cls.family_settings.get(family, {}), **(overrides or {})}
        unknown = sorted(k for k in overrides if k.split(".", 1)[0] not in cls.config_sections)
        if unknown:
            raise ValueError(
                f"override {unknown[0]!r} names no config section of agent {cls.name!r} "
                f"(sections: {', '.join(cls.config_sections)})"
            )
        pc = with_overrides(cls.policy_config, "policy", overrides)
        cfg = with_overrides(cls.train_config, "train", overrides)
        if steps is not None:
            cfg = dataclasses.replace(cfg, steps=int(steps))
        if seed is not None:
            cfg = dataclasses.replace(cfg, seed=int(seed))
        torch.set_num_threads(cfg.threads)
        obs = pc.observation
        state_fields, state_columns, state_size = (), None, 0
        if obs.reads_object_state:
            from vtbench.core.registry import get_task

            task = get_task(family)
            if not task.observable_fields:
                raise ValueError(
                    f"task {family!r} declares no observable_fields; agent {cls.name!r} reads "
                    f"the object state from them"
                )
            state_fields = tuple(task.observable_fields)
            state_columns = task.observable_columns()
            state_size = task.privileged_layout.size
        kwargs = cls.policy_class.window_kwargs(pc, state_columns, cfg.action_key)
        train_set = WindowDataset(data, "train", **kwargs)
        held_out = bool(dataset_files(data, "test"))
        if not held_out:
            warnings.warn(
                f"{data} has no held-out (test split) episodes; the open-loop error is measured "
                f"on training windows",
                stacklevel=2,
            )
        val_set = WindowDataset(data, "test" if held_out else "train", **kwargs)
        collection = meta.get("collection", {})
        first = train_set.episodes[0]
        shapes = ObservationShapes(
            image_size=int(collection.get("image_size", 0)),
            tactile=tuple(first.streams[obs.tactile_keys[0]].data.shape[1:])
            if obs.tactile_keys
            else ObservationShapes.tactile,
            proprio_dim=int(first.streams[obs.proprio_key].data.shape[1]),
            object_state_fields=state_fields,
            object_state_columns=tuple(state_columns or ()),
        )
        if state_columns is not None and first.streams["privileged"].data.shape[1] != state_size:
            raise ValueError(
                f"{data}'s privileged vectors have {first.streams['privileged'].data.shape[1]} "
                f"values; task {family!r}'s layout has {state_size}: rebuild the set"
            )
        context = TrainingContext(
            family=family,
            sensor=collection.get("sensor", ""),
            embodiment=collection.get("embodiment", ""),
            image_size=shapes.image_size,
            dataset_hash=dataset_hash(data),
        )
        extra = {
            "agent": cls.name,
            "recipe": dataset_recipe(data),
            "train_episodes": len(train_set.files),
            "train_windows": len(train_set),
            "val_episodes": len(val_set.files),
            "held_out": held_out,
        }
        return TrainingRun(pc, cfg, train_set, val_set, shapes, context, extra, overrides)

    @classmethod
    def build_policy(cls, run: TrainingRun) -> torch.nn.Module:
        """The untrained policy (seeded initial weights), its PCA tactile encoders fitted."""
        torch.manual_seed(run.train.seed)
        policy = cls.policy_class(run.policy, run.shapes)
        policy.fit(tactile_fit_frames(run.train_set, run.train.seed))
        return policy

    @classmethod
    def fit(
        cls, run: TrainingRun, policy: torch.nn.Module, out: Path, resume: bool, progress: bool
    ) -> dict[str, Any]:
        """Trains ``policy`` into ``out`` (one :class:`Trainer` run); a policy trained in stages
        overrides this."""
        return cls.trainer(run, policy, out, progress).run(resume=resume)

    @classmethod
    def trainer(
        cls,
        run: TrainingRun,
        policy: torch.nn.Module,
        out: Path,
        progress: bool,
        config: TrainConfig | None = None,
        extra: dict[str, Any] | None = None,
        metric=None,
    ) -> Trainer:
        """The :class:`Trainer` of ``policy`` on the run's windows (``config`` / ``extra`` /
        ``metric``: a stage's own settings, checkpoint entries and held-out metric, default the
        run's and the action error)."""
        return Trainer(
            policy,
            run.train_set,
            run.val_set,
            config if config is not None else run.train,
            out,
            run.context,
            {"policy": run.policy, "shapes": run.shapes},
            {**run.extra, **(extra or {})},
            progress,
            metric,
        )

    @classmethod
    def sweep_inference_steps(
        cls, data: str | Path, model: str | Path, steps: list[int], repeats: int = 20
    ) -> list[dict[str, Any]]:
        """Held-out RMSE and plan latency of a trained model for each DDIM step count.

        The windows and the sampling noise are the trainer's held-out ones, so the row of the
        trained step count repeats the last entry of ``eval.csv``; the latency is the median of
        ``repeats`` plans of one window (encoding included) on one thread.
        """
        import time

        from vtbench.data.torch_dataset import WindowDataset, dataset_files
        from vtbench.learning.trainer import collate, eval_indices, held_out_rmse

        loaded = LoadedPolicy(Path(model), cls.policy_class)
        obs = loaded.config.observation
        split = "test" if dataset_files(data, "test") else "train"
        cfg = config_from_dict(TrainConfig, loaded.checkpoint.configs["train"])
        columns = loaded.state_columns if obs.reads_object_state else None
        kwargs = cls.policy_class.window_kwargs(loaded.config, columns, cfg.action_key)
        val = WindowDataset(data, split, **kwargs)
        idx = eval_indices(cfg, len(val))
        one = collate(val, idx[:1])
        rows = []
        for n in steps:
            rmse = held_out_rmse(loaded.policy, val, idx, cfg.seed, n)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                loaded.policy.sample(one, torch.Generator().manual_seed(0), n)
                times.append(time.perf_counter() - t0)
            rows.append(
                {"steps": n, "rmse": rmse.tolist(), "plan_ms": 1e3 * float(np.median(times))}
            )
        return rows

    @classmethod
    def install(cls, model: Path, family: str) -> Path:
        """Copies a trained model (and its checksum) into the agent's checkpoint folder."""
        from vtbench.agents.checkpoint import sidecar_path, verify_checkpoint

        if cls.checkpoint_dir is None:
            raise ValueError(f"agent {cls.name!r} has no checkpoint folder to install into")
        verify_checkpoint(model)
        cls.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        dest = cls.checkpoint_dir / f"{family}{CHECKPOINT_SUFFIX}"
        shutil.copyfile(model, dest)
        shutil.copyfile(sidecar_path(model), sidecar_path(dest))
        return dest


def tactile_fit_frames(dataset, seed: int) -> dict[str, np.ndarray]:
    """Up to :data:`PCA_FIT_FRAMES` standardised tactile frames per pad from the training set."""
    out = {}
    for key in dataset.tactile_keys:
        streams = [ep.streams[key].data for ep in dataset.episodes]
        starts = np.cumsum([0] + [len(x) for x in streams])
        total = int(starts[-1])
        rng = np.random.default_rng([int(seed), 0xFC])
        if total > PCA_FIT_FRAMES:
            # Gather the chosen frames episode by episode rather than copying every frame first.
            idx = np.sort(rng.choice(total, PCA_FIT_FRAMES, replace=False))
            ep_of = np.searchsorted(starts, idx, side="right") - 1
            frames = np.stack([streams[e][i - starts[e]] for e, i in zip(ep_of, idx, strict=True)])
        else:
            frames = np.concatenate(streams)
        out[key] = dataset.normalizer.standardize(key, frames.astype(np.float32))
    return out


def dataset_recipe(root: Path) -> dict[str, Any] | None:
    """The recipe a dataset was built from (its manifest's), None for a hand-collected set."""
    path = Path(root) / "manifest.json"
    return json.loads(path.read_text()).get("recipe") if path.exists() else None


def dataset_hash(root: Path) -> str:
    """sha256 of the dataset's manifest (``vtbench data build`` writes it), else of its index."""
    for name in ("manifest.json", "index.jsonl"):
        path = Path(root) / name
        if path.exists():
            return hashlib.sha256(path.read_bytes()).hexdigest()
    return ""
