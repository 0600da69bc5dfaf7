"""Test settings (one BLAS/torch thread per process, headless EGL) and the shared probe dataset."""

import os

import pytest

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

# Three short expert episodes of the box indenter, one of them perturbed (recovery labels),
# small camera frames to keep rendering cheap.
PROBE = dict(
    task="probe",
    objects="box",
    episodes=3,
    recovery_fraction=0.34,
    image_size=32,
    max_attempts=10,
    progress=False,
)


@pytest.fixture(scope="session")
def probe_dataset(tmp_path_factory):
    """A small VT-Probe-v0 dataset collected once per session (do not modify it)."""
    from vtbench.data.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("probe_ds")
    summary = collect(CollectConfig(out=str(root), **PROBE))
    assert summary.new == 3 and not summary.gave_up
    return root


@pytest.fixture(scope="session")
def probe_all_dataset(tmp_path_factory):
    """The probe set collected in obs_mode "all": wrist depth frames and the wrist wrench
    besides the usual streams (the force-aware agents' inputs; do not modify it)."""
    from vtbench.data.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("probe_all")
    collect(CollectConfig(out=str(root), obs_mode="all", **PROBE))
    return root
