"""The dataset folder: episode files, ``index.jsonl`` and ``dataset.json``.

Layout::

    episodes/<object>/<embodiment>/<index>.h5            one per slot (vtbench.data.episode_file)
    failures/<object>/<embodiment>/<index>_a<attempt>.h5  failed attempts kept by --keep-failures
    index.jsonl                                          one line per file: path, sha256, size,
                                                         slot, seed, outcome
    dataset.json                                         collection settings, tactile bands, ...

Temporary files (``<name>.tmp-<pid>-<token>``, an episode being written) are never listed as
episodes. ``index.jsonl`` is a cache that :func:`rebuild_index` regenerates from the files alone;
:mod:`vtbench.data.verify` checks the files against it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from vtbench.atomic import TMP_MARK, is_tmp, write_bytes_atomic
from vtbench.data.episode_file import (
    EPISODE_SUFFIX,
    SCHEMA_VERSION,
    read_attrs,
    sha256_file,
    write_json_atomic,
)

INDEX_NAME = "index.jsonl"
DATASET_META = "dataset.json"
EPISODES_DIR = "episodes"
FAILURES_DIR = "failures"


def episode_files(root: str | Path, failures: bool = False) -> list[Path]:
    """Finished episode files under ``root`` (temporary files excluded), sorted."""
    root = Path(root)
    dirs = [root / EPISODES_DIR] + ([root / FAILURES_DIR] if failures else [])
    files: list[Path] = []
    for d in dirs:
        if d.is_dir():
            files.extend(p for p in d.rglob(f"*{EPISODE_SUFFIX}") if p.is_file() and not is_tmp(p))
    return sorted(files)


def temp_files(root: str | Path) -> list[Path]:
    return sorted(p for p in Path(root).rglob(f"*{TMP_MARK}*") if p.is_file())


def index_entry(root: str | Path, path: str | Path, attrs: dict | None = None) -> dict[str, Any]:
    """The index line of one episode file (computed from the file alone)."""
    root, path = Path(root), Path(path)
    attrs = attrs if attrs is not None else read_attrs(path)
    outcome = attrs.get("outcome", {})
    st = path.stat()
    return {
        "file": path.relative_to(root).as_posix(),
        "sha256": sha256_file(path),
        "bytes": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "kind": "failure" if FAILURES_DIR in path.relative_to(root).parts[:1] else "episode",
        "env_id": attrs.get("env_id"),
        "task": attrs.get("task"),
        "object": attrs.get("object"),
        "embodiment": attrs.get("embodiment"),
        "sensor": (attrs.get("sensor_spec") or {}).get("name"),
        "index": attrs.get("episode_index"),
        "attempt": attrs.get("attempt"),
        "seed": attrs.get("seed"),
        "perturbed": bool(attrs.get("perturbations_requested")),
        "success": bool(outcome.get("success", False)),
        "steps": int(attrs.get("n_steps", 0)),
    }


def load_index(root: str | Path) -> list[dict[str, Any]]:
    """Index entries (last entry per file wins; lines from an interrupted append are skipped)."""
    path = Path(root) / INDEX_NAME
    if not path.exists():
        return []
    entries: dict[str, dict] = {}
    for line in path.read_text().splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            continue  # a torn last line
        if isinstance(e, dict) and "file" in e:
            entries[e["file"]] = e
    return [entries[k] for k in sorted(entries)]


def append_index(root: str | Path, entry: dict[str, Any]) -> None:
    with open(Path(root) / INDEX_NAME, "a") as fh:
        fh.write(json.dumps(entry, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def update_index(root: str | Path, paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Recomputes the index entries of ``paths`` (rewritten files) and rewrites the index."""
    root = Path(root)
    entries = {e["file"]: e for e in load_index(root)}
    for p in paths:
        p = Path(p)
        entries[p.relative_to(root).as_posix()] = index_entry(root, p)
    out = [entries[k] for k in sorted(entries)]
    write_index(root, out)
    return out


def write_index(root: str | Path, entries: list[dict[str, Any]]) -> None:
    text = "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries)
    write_bytes_atomic(Path(root) / INDEX_NAME, text.encode())


def rebuild_index(root: str | Path, reuse: bool = True) -> list[dict[str, Any]]:
    """Regenerates ``index.jsonl`` from the episode files alone.

    With ``reuse``, an existing entry whose size and mtime still match is kept without re-hashing the
    file. Files that cannot be opened are left out (``vtbench data verify`` names them).
    """
    root = Path(root)
    old = {e["file"]: e for e in load_index(root)} if reuse else {}
    entries = []
    for path in episode_files(root, failures=True):
        rel = path.relative_to(root).as_posix()
        e = old.get(rel)
        st = path.stat()
        if e is not None and e.get("bytes") == st.st_size and e.get("mtime_ns") == st.st_mtime_ns:
            entries.append(e)
            continue
        try:
            entries.append(index_entry(root, path))
        except Exception:  # unreadable file: verify reports it
            continue
    write_index(root, entries)
    return entries


def load_dataset_meta(root: str | Path) -> dict[str, Any]:
    path = Path(root) / DATASET_META
    return json.loads(path.read_text()) if path.exists() else {}


def update_dataset_meta(root: str | Path, **changes) -> dict[str, Any]:
    meta = load_dataset_meta(root)
    meta.setdefault("format", "vtbench-dataset")
    meta.setdefault("schema_version", SCHEMA_VERSION)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(meta.get(k), dict):
            meta[k] = {**meta[k], **v}
        else:
            meta[k] = v
    write_json_atomic(Path(root) / DATASET_META, meta)
    return meta
