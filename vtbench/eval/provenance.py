"""Provenance: what produced a result (code, protocol, agent, library versions, machine)."""

from __future__ import annotations

import functools
import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

# Fields whose difference makes a run not bit-reproducible: results change across MuJoCo, numpy,
# scipy and torch versions, and across the vector instruction sets numpy's kernels and OpenBLAS
# dispatch on at run time (an AVX-512 host sums float arrays in another order than an AVX2 one).
REPRODUCIBILITY_FIELDS = ("mujoco", "numpy", "scipy", "torch", "cpu_isa", "machine")
# /proc/cpuinfo flags naming vector or arithmetic instruction-set extensions. Other flags
# (security mitigations such as ibrs or ssbd, virtualisation, power management) change no result.
_ISA_FLAG_PREFIXES = (
    "sse", "ssse", "avx", "fma", "f16c", "bmi", "amx", "sha", "aes", "vaes", "vpclmul",
    "pclmul", "gfni", "popcnt", "abm", "lzcnt", "movbe", "adx", "mmx", "3dnow", "xop", "neon",
    "asimd", "sve", "fp",
)  # fmt: skip


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def cpu_info() -> tuple[str, str]:
    """(CPU model name, space-separated sorted flags) from /proc/cpuinfo; 'unknown' elsewhere."""
    model, flags = platform.processor() or "unknown", ""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return model, flags
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "Hardware", "cpu model") and model in ("unknown", "", "x86_64"):
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = " ".join(sorted(value.split()))
    return model or "unknown", flags


def isa_flags(flags: str) -> str:
    """The instruction-set extensions among a space-separated ``/proc/cpuinfo`` flag list."""
    return " ".join(f for f in flags.split() if f.startswith(_ISA_FLAG_PREFIXES))


def _git(*args: str) -> str | None:
    """stdout of ``git args`` in the checkout vtbench is imported from; None if git fails there."""
    import vtbench

    root = Path(vtbench.__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            ["git", "-C", str(root), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """The commit of the checkout vtbench is imported from ('unknown' outside a checkout)."""
    commit = (_git("rev-parse", "HEAD") or "").strip()
    return commit or "unknown"


def uncommitted_changes() -> bool | None:
    """Whether tracked files of the checkout differ from its commit (None outside a checkout)."""
    out = _git("status", "--porcelain", "--untracked-files=no")
    return None if out is None else bool(out.strip())


def library_versions() -> dict[str, Any]:
    import vtbench

    return {
        "vtbench": vtbench.__version__,
        "mujoco": _version("mujoco"),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "torch": _version("torch"),
        "gymnasium": _version("gymnasium"),
        "python": platform.python_version(),
    }


def provenance(
    agent: str | None = None,
    checkpoint: str | None = None,
    checkpoint_sha256: str | None = None,
    protocol=None,
) -> dict[str, Any]:
    """Everything a results file records about how it was produced."""
    model, flags = cpu_info()
    prov = {
        **library_versions(),
        "git_commit": git_commit(),
        "protocol": None,
        "agent": agent,
        "checkpoint": checkpoint,
        "checkpoint_sha256": checkpoint_sha256,
        "cpu_model": model,
        "cpu_flags": flags,
        "cpu_isa": isa_flags(flags),
        "machine": platform.machine(),
        "platform": platform.platform(),
        "python_implementation": sys.implementation.name,
    }
    if protocol is not None:
        prov["protocol"] = {
            "name": protocol.name,
            "version": protocol.version,
            "hash": protocol.hash,
        }
    return prov


def reproducibility_differences(recorded: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """Which of :data:`REPRODUCIBILITY_FIELDS` differ between two provenance records."""
    diffs = []
    for key in REPRODUCIBILITY_FIELDS:
        a, b = recorded.get(key), current.get(key)
        if key == "cpu_isa" and "cpu_isa" not in recorded:
            # Results recorded before cpu_isa existed: their ISA is in the raw flags.
            a, b = (
                isa_flags(recorded.get("cpu_flags") or ""),
                isa_flags(current.get("cpu_flags") or ""),
            )
        if a != b:
            if key == "cpu_isa":
                fa, fb = set((a or "").split()), set((b or "").split())
                only_a, only_b = sorted(fa - fb)[:8], sorted(fb - fa)[:8]
                diffs.append(
                    f"CPU instruction sets differ (recorded only: {only_a}; here only: {only_b})"
                )
            else:
                diffs.append(f"{key}: recorded {a!r}, here {b!r}")
    return diffs
