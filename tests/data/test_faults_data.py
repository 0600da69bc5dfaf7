"""Faults during collection: a dying worker, SIGTERM to ``vtbench collect`` and re-running."""

import json
import os
import signal
import subprocess
import sys
import time

from vtbench.data import collect as C
from vtbench.data import store, verify

SMALL = dict(
    task="probe",
    objects="box,sphere",
    episodes=2,
    image_size=32,
    max_attempts=10,
    obs_mode="tactile",
    progress=False,
    label=False,
)
EXPECTED = [f"episodes/{o}/xarm7/{i:05d}.h5" for o in ("box", "sphere") for i in range(2)]


def _slot_files(root):
    return sorted(p.relative_to(root).as_posix() for p in store.episode_files(root))


def test_dying_collection_worker_is_retried_once_then_recorded(tmp_path, monkeypatch, capsys):
    from vtbench.core.registry import get_task

    cls = get_task("probe")
    bad = C.plan_slots(cls, ("box", "sphere"), 2)[1]
    bad_seeds = {bad.seed(a) for a in range(10)}
    real = C.run_expert_episode
    deaths = tmp_path / "deaths"

    def dying(env, seed, perturbations, attrs, *args):
        if int(seed) in bad_seeds:
            with open(deaths, "a") as f:
                f.write(f"{os.getpid()}\n")
            os._exit(1)
        return real(env, seed, perturbations, attrs, *args)

    monkeypatch.setattr(C, "run_expert_episode", dying)  # inherited by forked workers
    out = tmp_path / "ds"
    summary = C.collect(C.CollectConfig(out=str(out), workers=2, start_method="fork", **SMALL))
    assert list(summary.errors) == [bad.key] and "died (exit code 1)" in summary.errors[bad.key]
    pids = deaths.read_text().split()
    assert len(pids) == 2 and len(set(pids)) == 2  # tried once, retried once on a fresh worker
    assert summary.new == 3 and not summary.gave_up
    assert _slot_files(out) == [f for f in EXPECTED if bad.key not in f]
    assert not store.temp_files(out)
    meta = json.loads((out / "dataset.json").read_text())
    assert list(meta["last_collect"]["errors"]) == [bad.key]
    err = capsys.readouterr().err
    assert "retrying it on a fresh worker" in err and "recorded as errors" in err
    monkeypatch.setattr(C, "run_expert_episode", real)
    again = C.collect(C.CollectConfig(out=str(out), **SMALL))  # re-running fills the slot
    assert again.new == 1 and again.already_done == 3 and not again.errors
    assert _slot_files(out) == EXPECTED


# Enough episodes that the signal lands mid-collection on a loaded machine (4 could all finish
# between two polls of a starved test process).
SIGTERM_EPISODES = 6


def _sigterm_mid_collection(out, workers: int):
    cmd = [
        sys.executable,
        "-m",
        "vtbench.cli",
        "collect",
        "--task",
        "probe",
        "--objects",
        "box,sphere",
        "--episodes",
        str(SIGTERM_EPISODES),
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--image-size",
        "32",
        "--max-attempts",
        "10",
        "--no-progress",
        "--no-label",
        "--obs-mode",
        "tactile",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and len(_slot_files(out)) >= 1:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the collection finished before the signal"
        proc.send_signal(signal.SIGTERM)  # the collector only: it must stop its workers
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, err.decode()


def test_sigterm_stops_collection_cleanly_and_rerun_completes(tmp_path):
    out = tmp_path / "ds"
    rc, err = _sigterm_mid_collection(out, workers=2)
    assert rc != 0 and "interrupted" in err and "run the same command again" in err, err[-2000:]
    partial = _slot_files(out)
    total = 2 * SIGTERM_EPISODES
    assert 1 <= len(partial) < total
    assert not store.temp_files(out)  # no partial episode file
    assert not (out / C.LOCK_NAME).exists()
    assert verify.verify_dataset(out).passed  # every file on disk is a whole episode
    summary = C.collect(C.CollectConfig(out=str(out), **{**SMALL, "episodes": SIGTERM_EPISODES}))
    assert summary.already_done == len(partial) and summary.new == total - len(partial)
    assert _slot_files(out) == [
        f"episodes/{o}/xarm7/{i:05d}.h5" for o in ("box", "sphere") for i in range(SIGTERM_EPISODES)
    ]
    raw = [line for line in (out / store.INDEX_NAME).read_text().splitlines() if line]
    assert len(raw) == total
