"""Faults during evaluation: dying workers, SIGTERM/SIGINT, corrupt records and results files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings

import pytest

from vtbench.eval.protocols import build_work_list
from vtbench.eval.records import RecordsWarning, read_records
from vtbench.eval.runner import RECORDS_FILE, WORKER_ERROR, EvaluationError, evaluate

CLI = [sys.executable, "-c", "from vtbench.cli import main; raise SystemExit(main())"]


def _crash_agent_package(root, crash_seed: int) -> dict:
    """An out-of-tree agent (entry point ``fault_crash``) whose process dies on ``crash_seed``."""
    (root / "fake_vt_fault.py").write_text(
        textwrap.dedent(
            f"""
            import os
            import sys

            import numpy as np

            class Crash:
                features = ()
                env_kwargs = {{"obs_mode": "state"}}

                def reset(self, spec, seed):
                    if int(seed) == {int(crash_seed)}:
                        print(f"fault_crash: seed {{seed}} brings the worker down", file=sys.stderr)
                        os._exit(1)

                def act(self, obs):
                    return np.zeros(7, dtype=np.float32)

            def make(**kw):
                return Crash()
            """
        )
    )
    dist = root / "fake_vt_fault-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-vt-fault\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vtbench.agents]\nfault_crash = fake_vt_fault:make\n")
    path = os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]).strip(os.pathsep)
    return {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1"}


def test_dying_worker_is_retried_once_then_recorded_as_an_error(tmp_path):
    wl = build_work_list("quick", tasks="probe", overrides={"max_episode_steps": 10})
    bad = wl.items[1]
    env = _crash_agent_package(tmp_path, bad.seed)
    out = tmp_path / "run"
    cmd = [
        *CLI,
        "evaluate",
        "--agent",
        "fault_crash",
        "--protocol",
        "quick",
        "--tasks",
        "probe",
        "--max-episode-steps",
        "10",
        "--backend",
        "process",
        "--workers",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-3000:]  # an errored episode is not a result
    assert "1 episode(s) errored instead of running" in proc.stderr
    assert "retrying it on a fresh worker" in proc.stderr
    assert proc.stderr.count(f"while running episode {bad.key}") == 2  # the try and the retry
    lines = (out / RECORDS_FILE).read_text().splitlines()
    keys = [json.loads(line)["key"] for line in lines[1:]]
    assert sorted(keys) == sorted(i.key for i in wl.items)  # every episode exactly once
    _, records = read_records(out / RECORDS_FILE)
    errored = [r for r in records if r.get("error")]
    assert [r["key"] for r in errored] == [bad.key]
    (rec,) = errored
    assert rec["success"] is False and rec["fail"] == WORKER_ERROR and rec["attempts"] == 2
    assert "died (exit code 1)" in rec["error"]
    assert f"fault_crash: seed {bad.seed} brings the worker down" in rec["error"]  # its stderr
    assert all(r["fail"] != WORKER_ERROR and r["steps"] == 10 for r in records if r is not rec)
    cells = json.loads((out / "table.json").read_text())["cells"]
    by_cell = {(c["task"], c["setting"]): c for c in cells}
    cell = by_cell[(bad.task, bad.setting)]
    assert cell["errors"] == 1 and sum(c["errors"] for c in cells) == 1
    assert "errors" in (out / "table.csv").read_text().splitlines()[-len(cells) - 1]
    assert "1 episode(s) errored" in (out / "table.md").read_text()
    assert "1 episode(s) errored" in proc.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["complete"] and results["episodes"] == len(wl.items)


def _episode_keys(path) -> list[str]:
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"", "the records file ends with a torn line"
    docs = [json.loads(line) for line in lines[:-1]]  # every line is whole JSON
    assert docs[0]["type"] == "header"
    return [d["key"] for d in docs[1:]]


@pytest.mark.parametrize(
    ("backend", "sig"), [("process", signal.SIGTERM), ("local", signal.SIGINT)]
)
def test_signal_stops_evaluate_cleanly_and_resume_completes(tmp_path, backend, sig, evaluate_cmd):
    out = tmp_path / "run"
    path = out / RECORDS_FILE
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        evaluate_cmd(out, backend),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists() and len(path.read_bytes().splitlines()) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run finished before the signal"
        proc.send_signal(sig)  # the main process only: it must stop its workers itself
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = err.decode()
    assert proc.returncode == 128 + sig, err[-2000:]
    assert f"interrupted by {signal.Signals(sig).name}" in err and "--resume" in err
    wl = build_work_list("quick", tasks="probe")
    before = _episode_keys(path)
    assert 1 <= len(before) < len(wl.items) and len(set(before)) == len(before)
    assert not (out / "results.json").exists()
    _, recs_before = read_records(path)
    done = subprocess.run(
        evaluate_cmd(out, backend, "--resume"), env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    keys = _episode_keys(path)
    assert sorted(keys) == sorted(i.key for i in wl.items)  # nothing lost, nothing twice
    assert keys[: len(before)] == before  # what was on disk is kept as it was
    assert json.loads((out / "results.json").read_text())["complete"]
    _, recs = read_records(path)
    assert recs[: len(recs_before)] == recs_before


RESUME = [
    "evaluate",
    "--agent",
    "random",
    "--protocol",
    "quick",
    "--tasks",
    "probe",
    "--max-episode-steps",
    "5",
    "--no-progress",
    "--resume",
]


@pytest.mark.parametrize(
    "content",
    [
        b"\x00\x13garbage that is not JSON\n\xff\xfe\n",
        b'{\n "kind": "vtbench-eval-results",\n "records": []\n}\n',  # results.json, not records
        b'{"type":"header"}\n{"type":"episode","key":"a"}\nnot json\n{"type":"episode","key":"b"}\n',
    ],
    ids=["binary", "pretty-json", "corrupt-middle-line"],
)
def test_resume_on_a_corrupt_records_file_names_it_and_leaves_it(tmp_path, capsys, content):
    from vtbench.cli import main

    path = tmp_path / RECORDS_FILE
    path.write_bytes(content)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordsWarning)
        assert main([*RESUME, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"cannot resume {path}" in err and "left as it is" in err
    assert path.read_bytes() == content  # never overwritten, never truncated
    assert sorted(p.name for p in tmp_path.iterdir()) == [RECORDS_FILE]
    with pytest.raises(EvaluationError, match="cannot resume"):
        evaluate(build_work_list("quick", tasks="probe"), "random", out_dir=tmp_path, resume=True)
    assert path.read_bytes() == content


def test_leaderboard_on_a_corrupt_results_file_names_it_and_leaves_it(tmp_path, capsys):
    from vtbench.cli import main

    results = tmp_path / "board" / "results"
    results.mkdir(parents=True)
    bad = results / "expert-ci.json"
    content = b'{"kind": "vtbench-eval-results", "agent": {"name": "exp'  # truncated
    bad.write_bytes(content)
    for action in ("render", "check"):
        assert main(["leaderboard", action, "--dir", str(tmp_path / "board")]) == 2
        err = capsys.readouterr().err
        assert f"{bad} is not valid JSON" in err, err
        assert bad.read_bytes() == content
    assert not (tmp_path / "board" / "README.md").exists()
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_bytes(content)
    assert main(["leaderboard", "add", str(run), "--dir", str(tmp_path / "board")]) == 2
    assert f"{run / 'results.json'} is not valid JSON" in capsys.readouterr().err
    assert bad.read_bytes() == content
