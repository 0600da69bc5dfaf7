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
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import secrets
from pathlib import Path
from typing import Any

from vtbench.agents.registry import checkpoint_hash

FORMAT = 1
SIDECAR_SUFFIX = ".sha256"


class CheckpointError(ValueError):
    """A checkpoint file is missing its checksum, damaged, or not a weights-only checkpoint."""


def sidecar_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_sidecar(path: str | Path) -> Path:
    """(Re)writes the checksum sidecar of ``path`` from its current bytes."""
    path = Path(path)
    doc = {"file": path.name, "size": path.stat().st_size, "sha256": checkpoint_hash(path)}
    side = sidecar_path(path)
    _write_atomic(side, lambda f: f.write((json.dumps(doc, sort_keys=True) + "\n").encode()))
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
    _write_atomic(path, lambda f: torch.save(payload, f))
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
