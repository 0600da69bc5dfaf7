"""Atomic file writes: a reader (or a resumed run) sees the old file or the whole new one.

Every file vtbench writes that a crash must not leave half-written (episodes, indexes, dataset
metadata, checkpoints and their sidecars) goes through :func:`atomic_path`: the content is written
to a temporary sibling, fsynced, renamed over the target and the folder fsynced. Temporary names
carry the writer's pid (``<name>.tmp-<pid>-<hex>``), so a resumed collection can tell the leftovers
of a killed writer from the files of a live one.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

TMP_MARK = ".tmp-"


def tmp_path_for(path: Path) -> Path:
    """A fresh temporary sibling of ``path`` named for this process."""
    return path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}")


def is_tmp(path: Path) -> bool:
    return TMP_MARK in path.name


def fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path to write ``path``'s new content to (by any library: h5py, torch,
    plain ``open``); when the block ends without an error the file is fsynced and renamed onto
    ``path``, otherwise it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_path_for(path)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(path.parent)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
