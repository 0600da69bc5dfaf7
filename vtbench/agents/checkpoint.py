"""Checkpoints of learned agents: ``torch.save`` files checked by sha256, loaded weights-only.

:func:`save_checkpoint` writes ``{"format", "state_dict", "meta"}`` with ``torch.save`` atomically
(temporary file, fsync, rename) and a sidecar ``<file>.sha256`` (JSON: file name, size, sha256 of
the file's bytes). :func:`load_checkpoint` checks size and sha256 against the sidecar before
unpickling anything (a truncated or byte-flipped file raises :class:`CheckpointError`, a
``ValueError`` naming the file and what is wrong) and then loads with
``torch.load(..., weights_only=True)``: tensors, containers and primitives only, so a pickle whose
objects run code on load (``__reduce__``) is refused even when its sidecar matches.
:func:`checkpoint_hash` (``vtbench.agents.registry.checkpoint_hash``) is the sha256 of the file's
bytes, the value recorded for provenance.

Model checkpoints (learned agents) are the same format with a structured ``meta``:
:func:`save_model_checkpoint` stores, beside the state dict, the model's configs (dataclasses as
dicts), the normalisation statistics, the :class:`TrainingContext` (task family, sensor,
embodiment, image size, dataset manifest hash) and the commit that trained it, optionally with
the floating tensors stored as float16 (half the bytes of committed weights; loaded back as
float32). :func:`load_model_checkpoint` refuses a file that is not a model checkpoint, and
:func:`check_compatible` refuses one trained for another family, sensor, embodiment or image
size than requested, naming both.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtbench.agents.registry import checkpoint_hash
from vtbench.atomic import atomic_path, write_bytes_atomic

FORMAT = 1
SIDECAR_SUFFIX = ".sha256"


class CheckpointError(ValueError):
    """A checkpoint file is missing its checksum, damaged, or not a weights-only checkpoint."""


class CheckpointMismatchError(CheckpointError):
    """A model checkpoint was trained for another task family, sensor, embodiment or image size."""


def sidecar_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def write_sidecar(path: str | Path) -> Path:
    """(Re)writes the checksum sidecar of ``path`` from its current bytes."""
    path = Path(path)
    doc = {"file": path.name, "size": path.stat().st_size, "sha256": checkpoint_hash(path)}
    side = sidecar_path(path)
    write_bytes_atomic(side, (json.dumps(doc, sort_keys=True) + "\n").encode())
    return side


def save_checkpoint(
    path: str | Path, state_dict: dict[str, Any], meta: dict[str, Any] | None = None
) -> str:
    """Saves ``state_dict`` (tensors) and ``meta`` (JSON-able) to ``path``; returns its sha256."""
    import torch

    path = Path(path)
    meta = dict(meta or {})
    try:
        json.dumps(meta)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint meta must be JSON-serialisable: {exc}") from exc
    if not isinstance(state_dict, dict):
        raise TypeError(f"state_dict must be a dict, got {type(state_dict).__name__}")
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "state_dict": state_dict, "meta": meta}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(payload, f)
    write_sidecar(path)
    return checkpoint_hash(path)


def verify_checkpoint(path: str | Path) -> str:
    """Checks ``path`` against its sidecar; returns the sha256 or raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    side = sidecar_path(path)
    try:
        doc = json.loads(side.read_text())
        want_size, want_hash = int(doc["size"]), str(doc["sha256"])
    except FileNotFoundError:
        raise CheckpointError(
            f"checkpoint {path}: its checksum file {side.name} is missing, so its integrity "
            f"cannot be checked (re-save it with save_checkpoint)"
        ) from None
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path}: unreadable checksum file {side}: {exc}") from exc
    size = path.stat().st_size
    if size < want_size:
        raise CheckpointError(
            f"checkpoint {path} is truncated: {size} bytes, {want_size} expected ({side.name})"
        )
    if size != want_size:
        raise CheckpointError(
            f"checkpoint {path} has the wrong size: {size} bytes, {want_size} expected "
            f"({side.name})"
        )
    got = checkpoint_hash(path)
    if got != want_hash:
        raise CheckpointError(
            f"checkpoint {path} is corrupted: sha256 {got} does not match {want_hash} recorded "
            f"in {side.name}"
        )
    return got


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> tuple[dict, dict]:
    """Verifies and loads a checkpoint; returns ``(state_dict, meta)``."""
    import torch

    path = Path(path)
    verify_checkpoint(path)
    if not zipfile.is_zipfile(path):
        raise CheckpointError(
            f"checkpoint {path} is not a vtbench checkpoint: not the zip archive torch.save writes"
        )
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(
            f"checkpoint {path} was refused: it holds objects other than tensors, containers and "
            f"primitives (weights-only loading): {str(exc).splitlines()[0]}"
        ) from exc
    except (RuntimeError, EOFError, OSError) as exc:
        raise CheckpointError(f"checkpoint {path} cannot be read by torch.load: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(
            f"checkpoint {path} is not a vtbench checkpoint (format "
            f"{payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r})"
        )
    return payload["state_dict"], payload["meta"]


MODEL_KIND = "model"
STORAGE_DTYPES = ("float32", "float16")


@dataclass(frozen=True)
class TrainingContext:
    """What a model was trained on; an agent refuses to run it anywhere else.

    ``family``, ``sensor`` and ``embodiment`` are names, or tuples of names for a model trained on
    several (e.g. both embodiments); ``image_size`` is the (height, width) of the camera images it
    saw (None without images); ``dataset_hash`` identifies the training data (the sha256 of the
    dataset's manifest).
    """

    family: str | tuple[str, ...]
    sensor: str | tuple[str, ...]
    embodiment: str | tuple[str, ...]
    image_size: tuple[int, int] | None = None
    dataset_hash: str = ""

    def __post_init__(self):
        for name in ("family", "sensor", "embodiment"):
            value = getattr(self, name)
            if isinstance(value, list | tuple):
                object.__setattr__(self, name, tuple(str(v) for v in value))
        object.__setattr__(self, "image_size", image_hw(self.image_size))

    def allows(self, name: str, value) -> bool:
        """Whether the model was trained for ``value`` of the field ``name``."""
        trained = getattr(self, name)
        if name == "image_size":
            return trained == image_hw(value)
        return value in trained if isinstance(trained, tuple) else value == trained


def image_hw(size) -> tuple[int, int] | None:
    """An image size given as an int (square), a pair or None, as ``(height, width)``."""
    if size is None:
        return None
    if isinstance(size, int):
        return (size, size)
    h, w = size
    return (int(h), int(w))


@dataclass(frozen=True)
class ModelCheckpoint:
    """A loaded model checkpoint: float32 weights, configs and statistics as saved."""

    path: Path
    sha256: str
    state_dict: dict[str, Any]
    configs: dict[str, dict[str, Any]]
    normalizer: dict[str, Any]
    context: TrainingContext
    commit: str
    storage_dtype: str
    extra: dict[str, Any]


def _as_dict(name: str, config) -> dict[str, Any]:
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return dataclasses.asdict(config)
    if isinstance(config, dict):
        return dict(config)
    raise TypeError(f"config {name!r} must be a dataclass or a dict, got {type(config).__name__}")


def _to_storage(state_dict: dict[str, Any], dtype: str) -> dict[str, Any]:
    import torch

    if dtype not in STORAGE_DTYPES:
        raise ValueError(f"storage dtype {dtype!r}; valid: {', '.join(STORAGE_DTYPES)}")
    target = torch.float16 if dtype == "float16" else torch.float32
    out = {}
    for key, t in state_dict.items():
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"state_dict[{key!r}] is a {type(t).__name__}, not a tensor")
        t = t.detach().cpu()
        if t.is_floating_point():
            cast = t.to(target)
            if not torch.isfinite(cast).all() and torch.isfinite(t).all():
                raise ValueError(
                    f"state_dict[{key!r}] overflows {dtype} (max |x| = {t.abs().max().item():g}); "
                    f"save it as float32"
                )
            t = cast
        out[key] = t.contiguous()
    return out


def save_model_checkpoint(
    path: str | Path,
    state_dict: dict[str, Any],
    *,
    configs: dict[str, Any],
    normalizer: dict[str, Any],
    context: TrainingContext,
    extra: dict[str, Any] | None = None,
    storage_dtype: str = "float32",
) -> str:
    """Saves a learned model with everything needed to rebuild and check it; returns its sha256.

    ``configs`` maps a name (e.g. ``"unet"``) to a config dataclass (or dict); ``normalizer``
    holds the JSON-able normalisation statistics; ``extra`` any other JSON-able facts (epochs,
    losses). ``storage_dtype="float16"`` halves the file for weights committed to the repository.
    """
    from vtbench.eval.provenance import git_commit

    if not isinstance(context, TrainingContext):
        raise TypeError(f"context must be a TrainingContext, got {type(context).__name__}")
    meta = {
        "kind": MODEL_KIND,
        "configs": {name: _as_dict(name, c) for name, c in configs.items()},
        "normalizer": normalizer,
        "context": dataclasses.asdict(context),
        "commit": git_commit(),
        "storage_dtype": storage_dtype,
        "extra": dict(extra or {}),
    }
    return save_checkpoint(path, _to_storage(state_dict, storage_dtype), meta)


def load_model_checkpoint(path: str | Path, map_location: str = "cpu") -> ModelCheckpoint:
    """Verifies and loads a model checkpoint (floating tensors as float32)."""
    path = Path(path)
    state_dict, meta = load_checkpoint(path, map_location)
    if meta.get("kind") != MODEL_KIND:
        raise CheckpointError(
            f"checkpoint {path} is not a model checkpoint (meta kind {meta.get('kind')!r}, "
            f"{MODEL_KIND!r} expected): it was not written by save_model_checkpoint"
        )
    try:
        context = TrainingContext(**meta["context"])
        ckpt = ModelCheckpoint(
            path=path,
            sha256=checkpoint_hash(path),
            state_dict={
                k: v.float() if v.is_floating_point() else v for k, v in state_dict.items()
            },
            configs=meta["configs"],
            normalizer=meta["normalizer"],
            context=context,
            commit=meta["commit"],
            storage_dtype=meta["storage_dtype"],
            extra=meta["extra"],
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint {path} has incomplete model metadata: {exc!r}") from exc
    return ckpt


def check_compatible(
    checkpoint: ModelCheckpoint,
    *,
    family: str | None = None,
    sensor: str | None = None,
    embodiment: str | None = None,
    image_size=None,
) -> None:
    """Raises :class:`CheckpointMismatchError` if the checkpoint was trained for something else.

    Each argument given is compared with the checkpoint's :class:`TrainingContext` (None: not
    checked); the error names the file and, for every difference, both values.
    """
    ctx = checkpoint.context
    wanted = {
        "family": family,
        "sensor": sensor,
        "embodiment": embodiment,
        "image_size": image_hw(image_size),
    }
    diffs = [
        f"{name} {getattr(ctx, name)!r} (requested {want!r})"
        for name, want in wanted.items()
        if want is not None and not ctx.allows(name, want)
    ]
    if diffs:
        raise CheckpointMismatchError(
            f"checkpoint {checkpoint.path} was trained for another setting: " + "; ".join(diffs)
        )
