"""The runner: backend equivalence, records, interruption and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import pytest

from vtbench.eval.records import RecordsWarning, read_records
from vtbench.eval.runner import (
    RECORDS_FILE,
    EvaluationError,
    evaluate,
    outcome,
    run_items,
)


def outcomes(records):
    return sorted((outcome(r) for r in records), key=lambda o: o["key"])


@pytest.fixture(scope="module")
def local_run(tiny_worklist, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return evaluate(tiny_worklist, "expert", backend="local", out_dir=out)


def test_local_run_records_everything(local_run, tiny_worklist):
    recs = local_run.records
    assert local_run.complete and len(recs) == len(tiny_worklist.items) == 5
    assert [r["key"] for r in recs] == [i.key for i in tiny_worklist.items]
    needed = {
        "env_id",
        "task",
        "setting",
        "object",
        "seed",
        "success",
        "fail",
        "progress",
        "tangential_deformation_mean",
        "tangential_deformation_max",
        "recovery_steps",
        "steps",
        "wall_time_s",
        "key",
    }
    assert all(needed <= set(r) for r in recs)
    assert any(r["success"] for r in recs)
    o = [r for r in recs if r["setting"] == "O"]
    assert all(r["perturbation_step"] is None and r["recovery_steps"] is None for r in o)
    p = [r for r in recs if r["setting"] == "P"]
    assert [r["perturbations_applied"][0]["direction"] for r in p] == ["up", "down"]
    for r in p:
        assert r["perturbation_step"] is not None
        if r["recovery_steps"] is not None:
            assert r["contact_broken"] and r["recovery_steps"] > 0
    for r in recs:
        if r["contact_steps"]:
            assert 0 <= r["tangential_deformation_mean"] <= r["tangential_deformation_max"]
    header, on_disk = read_records(local_run.out_dir / RECORDS_FILE)
    assert header["agent"]["name"] == "expert"
    assert header["protocol"]["hash"] == tiny_worklist.protocol.hash
    prov = header["provenance"]
    for key in (
        "vtbench",
        "git_commit",
        "mujoco",
        "numpy",
        "torch",
        "cpu_model",
        "cpu_flags",
        "cpu_isa",
        "scipy",
        "python",
        "protocol",
        "agent",
        "checkpoint_sha256",
    ):
        assert key in prov
    assert prov["checkpoint_sha256"] is None
    assert outcomes(on_disk) == outcomes(recs)
    results = json.loads((local_run.out_dir / "results.json").read_text())
    assert results["provenance"]["protocol"]["name"] == "tiny" and results["complete"]


def test_process_backend_matches_local(local_run, tiny_worklist):
    recs = [r for r, _ in run_items(tiny_worklist.items, "expert", "process", workers=2)]
    assert outcomes(recs) == outcomes(local_run.records)


def test_ray_backend_matches_local(local_run, tiny_worklist):
    import ray  # noqa: F401  (test extra: the ray backend must be tested, not skipped)

    recs = [r for r, _ in run_items(tiny_worklist.items, "expert", "ray", workers=2)]
    assert outcomes(recs) == outcomes(local_run.records)


def test_random_agent_is_reproducible(short_worklist):
    items = short_worklist.items[:2]
    a = [r for r, _ in run_items(items, "random")]
    b = [r for r, _ in run_items(list(reversed(items)), "random")]
    c = [r for r, _ in run_items(items, "random", reuse_envs=False)]
    assert outcomes(a) == outcomes(b) == outcomes(c)


def test_interrupted_run_resumes_without_loss_or_duplicates(local_run, tiny_worklist, tmp_path):
    def stop_after_three(record, records):
        if len(records) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(tiny_worklist, "expert", out_dir=tmp_path, on_record=stop_after_three)
    path = tmp_path / RECORDS_FILE
    _, partial = read_records(path)
    assert len(partial) == 2
    with open(path, "a") as f:  # the process died in the middle of writing a line
        f.write('{"type": "episode", "key": "VT-Probe-v0/O/sph')
    with pytest.raises(EvaluationError, match="--resume"):
        evaluate(tiny_worklist, "expert", out_dir=tmp_path)
    with pytest.warns(RecordsWarning, match="torn last line"):
        run = evaluate(tiny_worklist, "expert", out_dir=tmp_path, resume=True)
    assert run.new_records == 3 and run.complete
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 5  # header + one line per episode, the torn tail gone
    keys = [json.loads(line)["key"] for line in lines[1:]]
    assert sorted(keys) == sorted(i.key for i in tiny_worklist.items)
    assert outcomes(run.records) == outcomes(local_run.records)
    again = evaluate(tiny_worklist, "expert", out_dir=tmp_path, resume=True)
    assert again.new_records == 0 and len(path.read_text().splitlines()) == 6
    with pytest.raises(EvaluationError, match="agent name"):
        evaluate(tiny_worklist, "random", out_dir=tmp_path, resume=True)


def test_partial_runs_with_limit(short_worklist, tmp_path):
    first = evaluate(short_worklist, "random", out_dir=tmp_path, limit=2)
    assert first.new_records == 2 and not first.complete
    assert all(r["steps"] <= 40 for r in first.records)
    second = evaluate(short_worklist, "random", out_dir=tmp_path, resume=True, limit=2)
    assert second.new_records == 2 and len(second.records) == 4


def test_killed_process_backend_run_resumes(local_run, tiny_worklist, tmp_path, evaluate_cmd):
    """SIGKILL a `vtbench evaluate --backend process` run mid-way, then resume it."""
    out = tmp_path / "run"
    cmd = evaluate_cmd(out, "process")
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    path = out / RECORDS_FILE
    try:
        deadline = time.time() + 60
        while time.time() < deadline and proc.poll() is None:
            if path.exists() and len(path.read_bytes().splitlines()) >= 3:
                break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordsWarning)
        _, before = read_records(path)
    assert 2 <= len(before) <= 6, proc.stderr.read().decode()[-2000:]
    from vtbench.eval.protocols import build_work_list

    wl = build_work_list("quick", tasks="probe")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordsWarning)
        run = evaluate(wl, "expert", out_dir=out, resume=True)
    assert run.complete and run.new_records == len(wl.items) - len(before)
    keys = [json.loads(line)["key"] for line in path.read_text().splitlines()[1:]]
    assert sorted(keys) == sorted(i.key for i in wl.items)  # nothing lost, nothing twice
    by_key = {o["key"]: o for o in outcomes(run.records)}
    for r in before:  # what was recorded before the kill is kept as it was
        assert outcome(r) == by_key[r["key"]]


def test_chunked_agent_runs_through_the_runner_and_features_are_checked(short_worklist):
    import numpy as np

    from vtbench.agents.registry import register_agent, unregister_agent
    from vtbench.agents.runtime import ChunkedAgent

    class Hold(ChunkedAgent):
        features = ("proprio", "tactile_left", "tactile_right")
        env_kwargs = {"obs_mode": "tactile"}  # noqa: RUF012

        def plan(self, window):
            assert window["tactile_left"].shape[0] == 8 and window["proprio"].shape[0] == 2
            return np.tile([0.0, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0], (6, 1))

    class NeedsCamera(Hold):
        features = ("rgb_wrist",)

    register_agent("test_hold", Hold)
    register_agent("test_camera", NeedsCamera)
    try:
        item = short_worklist.items[0]
        ((rec, _),) = run_items([item], "test_hold")
        assert rec["steps"] == 40 and rec["key"] == item.key
        with pytest.raises(EvaluationError, match=r"observation keys \['rgb_wrist'\]"):
            list(run_items([item], "test_camera"))
    finally:
        unregister_agent("test_hold")
        unregister_agent("test_camera")


def test_a_dying_worker_is_an_error_not_a_hang(short_worklist, tmp_path, monkeypatch):
    """A worker process that dies (segfault, OOM, os._exit) names the episode it was running."""
    (tmp_path / "fake_vt_crash.py").write_text(
        "import os\n"
        "class Crash:\n"
        "    features = ()\n"
        "    env_kwargs = {'obs_mode': 'state'}\n"
        "    def reset(self, spec, seed):\n"
        "        pass\n"
        "    def act(self, obs):\n"
        "        os._exit(3)\n"
        "def make(**kw):\n"
        "    return Crash()\n"
    )
    dist = tmp_path / "fake_vt_crash-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-vt-crash\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vtbench.agents]\nfake_crash = fake_vt_crash:make\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    item = short_worklist.items[0]
    with pytest.raises(
        EvaluationError,
        match=rf"died \(exit code 3\) while running episode "
        rf"{item.key}",
    ):
        list(run_items([item], "fake_crash", "process", workers=1))


def test_an_unguarded_script_fails_at_once_saying_what_to_do(tmp_path):
    """A new user's script: an agent registered at module level, evaluate with the process
    backend and no main guard. Each worker would re-run the script; it must fail before any
    worker starts or any file is written."""
    script = tmp_path / "my_eval.py"
    script.write_text(
        "from vtbench.agents.builtin import RandomAgent\n"
        "from vtbench.agents.registry import register_agent\n"
        "from vtbench.eval.protocols import build_work_list\n"
        "from vtbench.eval.runner import evaluate\n"
        "\n"
        "register_agent('my_random', RandomAgent)\n"
        "wl = build_work_list('quick', tasks='probe', overrides={'max_episode_steps': 5})\n"
        "evaluate(wl, 'my_random', backend='process', workers=2, out_dir='run')\n"
    )
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 1
    assert "EvaluationError" in proc.stderr and "my_eval.py" in proc.stderr
    assert "(line 8)" in proc.stderr and 'if __name__ == "__main__":' in proc.stderr
    assert "register_agent calls stay at module level" in proc.stderr
    assert not (tmp_path / "run").exists()  # nothing was written, no worker started
