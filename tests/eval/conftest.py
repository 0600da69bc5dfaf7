"""Shared fixtures of the evaluation tests: a tiny protocol on VT-Probe-v0."""

from __future__ import annotations

import sys

import pytest

from vtbench.eval.protocols import Protocol, Rule, build_work_list

# 1 trial per indenter (O) and 2 perturbed trials (P, up then down) on the probe: 5 short episodes.
TINY = Protocol(
    "tiny",
    1,
    (
        Rule("O", ("probe",), 1),
        Rule(
            "P",
            ("probe",),
            2,
            objects="first",
            perturbation={
                "kind": "vertical_displacement",
                "distance_m": 0.02,
                "after_contact_steps": 10,
                "duration_s": 0.1,
            },
        ),
    ),
    ("probe",),
)


@pytest.fixture(scope="session")
def tiny_worklist():
    return build_work_list(TINY)


@pytest.fixture(scope="session")
def short_worklist():
    """The tiny protocol cut to 40 control steps per episode (for the random agent)."""
    return build_work_list(TINY, overrides={"max_episode_steps": 40})


_CLI = [sys.executable, "-c", "from vtbench.cli import main; raise SystemExit(main())"]


@pytest.fixture(scope="session")
def evaluate_cmd():
    """Builds the command line of a ``vtbench evaluate`` subprocess: the expert on the quick
    protocol's probe cells, into ``out``, with 2 workers for the process backend."""

    def command(out, backend: str, *extra: str) -> list[str]:
        return [
            *_CLI,
            "evaluate",
            "--agent",
            "expert",
            "--protocol",
            "quick",
            "--tasks",
            "probe",
            "--backend",
            backend,
            "--workers",
            "2" if backend == "process" else "1",
            "--out",
            str(out),
            "--no-progress",
            *extra,
        ]

    return command
