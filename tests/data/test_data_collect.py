"""Collection: seeds disjoint from evaluation, slots, resume after a kill, recovery labels."""

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py  # a declared dependency: fail, never skip
import numpy as np
import pytest

from vtbench.core.registry import get_task
from vtbench.data import collect as C
from vtbench.data import episode_file, store, verify
from vtbench.eval.protocols import is_evaluation_seed


def test_collection_seeds_are_not_evaluation_seeds(probe_dataset):
    from vtbench.eval.protocols import EVAL_SEED_RANGE, PROTOCOLS, build_work_list

    probe = get_task("probe")
    slots = C.plan_slots(probe, probe.train_objects, 50, "both", 0.2)
    seeds = [s.seed(a) for s in slots for a in range(5)]
    assert all(0 <= s < C.COLLECT_SEED_SPAN for s in seeds)
    C.check_collection_seeds(seeds)  # does not raise
    eval_seeds = {
        i.seed for name, p in PROTOCOLS.items() for i in build_work_list(name, tasks=p.tasks).items
    }
    assert eval_seeds and not eval_seeds & set(seeds)
    assert all(EVAL_SEED_RANGE[0] <= s < EVAL_SEED_RANGE[1] for s in eval_seeds)
    stored = [e["seed"] for e in store.load_index(probe_dataset)]
    assert stored and not set(stored) & eval_seeds
    assert not any(is_evaluation_seed(s) for s in stored)


def test_overlap_with_evaluation_seeds_raises(tmp_path):
    with pytest.raises(C.SeedOverlapError):
        C.check_collection_seeds([5, 10**8 + 7])
    from vtbench.eval.protocols import build_work_list

    one = build_work_list("ci", tasks=("probe",)).items[0].seed
    with pytest.raises(C.SeedOverlapError):
        C.check_collection_seeds([one])
    cfg = C.CollectConfig(
        task="probe",
        out=str(tmp_path / "d"),
        objects="box",
        episodes=2,
        seed_base=10**8,
        progress=False,
    )
    with pytest.raises(C.SeedOverlapError):
        C.collect(cfg)
    assert not (tmp_path / "d").exists()  # raised before anything was written


def test_the_evaluation_seed_range_is_checked_beyond_the_protocol_seeds():
    assert is_evaluation_seed(10**8) and is_evaluation_seed(2 * 10**8 - 1)
    assert not is_evaluation_seed(10**8 - 1) and not is_evaluation_seed(2 * 10**8)
    assert 150_000_000 not in C.protocol_seeds()  # in the range, though no protocol uses it
    with pytest.raises(C.SeedOverlapError):
        C.check_collection_seeds([150_000_000])


def test_slot_plan_objects_embodiments_and_recovery_fraction():
    probe = get_task("probe")
    assert C.resolve_objects(probe, "train") == probe.train_objects
    assert C.resolve_objects(probe, "box,sphere") == ("box", "sphere")
    with pytest.raises(ValueError, match="valid"):
        C.resolve_objects(probe, "box,teapot")
    slots = C.plan_slots(probe, ("box", "sphere"), 10, "both", 0.2)
    assert len(slots) == 20 and len({s.key for s in slots}) == 20
    for obj in ("box", "sphere"):
        mine = [s for s in slots if s.object == obj]
        assert [s.embodiment for s in mine[:4]] == ["xarm7", "tacumi", "xarm7", "tacumi"]
        for emb in C.EMBODIMENTS:
            seq = [s for s in mine if s.embodiment == emb]
            assert sum(s.perturb is not None for s in seq) == 1  # floor(0.2 * 5)
    kinds = [s.perturb for s in C.plan_slots(probe, ("box",), 20, "xarm7", 0.5) if s.perturb]
    assert kinds[:4] == ["vertical_displacement", "push", "vertical_displacement", "push"]
    # Seeds depend only on the slot and the attempt.
    s = slots[3]
    assert s.seed(0) == C.collection_seed(s.env_id, s.object, s.embodiment, s.index, 0)
    assert s.seed(0) != s.seed(1)


def test_perturbation_specs_are_the_p_protocol_kinds():
    probe = get_task("probe")
    vd, push = [s for s in C.plan_slots(probe, ("box",), 10, "xarm7", 0.5) if s.perturb][:2]
    (p,) = C.perturbation_specs(vd, 123, 0.1)
    assert p["kind"] == "vertical_displacement" and p["distance_m"] == 0.02
    assert 20 <= p["after_contact_steps"] <= 60
    (q,) = C.perturbation_specs(push, 123, 0.1)
    assert q["kind"] == "push" and 0.5 <= np.linalg.norm(q["force"]) <= 10.0
    assert C.perturbation_specs(vd, 123, 0.1) == [p]  # deterministic


def test_recovery_labels(probe_dataset):
    meta = store.load_dataset_meta(probe_dataset)
    band = meta["tactile_bands"]["probe/xense"]
    assert band["load_mm"][0] < band["load_mm"][1] and band["episodes"] == 2
    perturbed = [e for e in store.load_index(probe_dataset) if e["perturbed"]]
    assert len(perturbed) == 1
    ep = episode_file.load_episode(probe_dataset / perturbed[0]["file"])
    n = ep.n_steps
    for name in episode_file.LABEL_STREAMS:
        assert ep.labels[name].shape == (n + 1,)
    (applied,) = ep.attrs["perturbations_applied"]
    rec = np.flatnonzero(ep.labels["recovery"])
    assert rec.size >= 6 and rec[0] == applied["step"] + 1  # from the perturbation on
    assert np.all(np.diff(rec) == 1)  # one contiguous segment
    assert ep.label_attrs["band"] == band
    normal = episode_file.load_episode(probe_dataset / "episodes/box/xarm7/00000.h5")
    assert normal.labels["recovery"].sum() == 0
    # Relabelling with the same band leaves the files alone.
    from vtbench.data.labels import label_dataset

    s = label_dataset(probe_dataset)
    assert s["labelled"] == 0 and s["unchanged"] == 3


def _slot_files(root):
    return sorted(p.relative_to(root).as_posix() for p in store.episode_files(root))


def test_resume_after_killed_collection_no_duplicates_no_losses(tmp_path):
    # Enough episodes that the kill, sent once two are on disk, lands well before the end
    # (probe episodes take a fraction of a second each).
    per_object = 6
    out = tmp_path / "ds"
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
        str(per_object),
        "--out",
        str(out),
        "--workers",
        "2",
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
        cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and len(_slot_files(out)) >= 2:
                break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the collector, its forkserver and workers
        proc.wait()
    # SIGKILL lands asynchronously: let the workers that held temp files die before resuming.
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(
        C._pid_alive(C.temp_file_pid(p)) for p in store.temp_files(out)
    ):
        time.sleep(0.05)
    partial = _slot_files(out)
    assert 1 <= len(partial) < 2 * per_object, "the kill should land mid-collection"
    first = {f: episode_file.sha256_file(out / f) for f in partial}
    resume = C.CollectConfig(
        task="probe",
        out=str(out),
        objects="box,sphere",
        episodes=per_object,
        image_size=32,
        max_attempts=10,
        obs_mode="tactile",
        progress=False,
        label=False,
    )
    summary = C.collect(resume)
    files = _slot_files(out)
    expected = [
        f"episodes/{o}/xarm7/{i:05d}.h5" for o in ("box", "sphere") for i in range(per_object)
    ]
    assert files == expected  # nothing lost, nothing duplicated
    assert summary.already_done == len(partial) and summary.new == 2 * per_object - len(partial)
    assert all(episode_file.sha256_file(out / f) == h for f, h in first.items())  # untouched
    index = store.load_index(out)
    raw = [line for line in (out / store.INDEX_NAME).read_text().splitlines() if line]
    assert [e["file"] for e in index] == expected and len(raw) == 2 * per_object
    assert not store.temp_files(out)
    assert verify.verify_dataset(out).passed
    # Running again does nothing.
    again = C.collect(resume)
    assert again.new == 0 and again.already_done == 2 * per_object


def test_failed_attempts_are_replaced_deterministically_and_kept_on_request(probe_dataset):
    for e in store.load_index(probe_dataset):
        attrs = episode_file.read_attrs(probe_dataset / e["file"])
        slot = next(
            s
            for s in C.plan_slots(get_task("probe"), ("box",), 3, "xarm7", 0.34)
            if s.index == attrs["episode_index"]
        )
        assert attrs["seed"] == slot.seed(attrs["attempt"])  # the first successful attempt


def test_collect_cli_both_embodiments_keep_failures(tmp_path, capsys):
    from vtbench.cli import main

    out = tmp_path / "both"
    rc = main(
        [
            "collect",
            "--task",
            "probe",
            "--objects",
            "cylinder",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--embodiment",
            "both",
            "--keep-failures",
            "--image-size",
            "32",
            "--obs-mode",
            "tactile",
            "--no-progress",
            "--max-attempts",
            "10",
        ]
    )
    assert rc == 0
    assert "2 new episode(s)" in capsys.readouterr().out
    files = _slot_files(out)
    assert files == ["episodes/cylinder/tacumi/00001.h5", "episodes/cylinder/xarm7/00000.h5"]
    fails = [e for e in store.load_index(out) if e["kind"] == "failure"]
    for e in fails:
        assert not e["success"] and e["file"].startswith("failures/cylinder/")
    assert verify.verify_dataset(out).passed


def test_resume_with_other_settings_is_refused(dataset_copy):
    cfg = C.CollectConfig(
        task="probe",
        out=str(dataset_copy),
        objects="box",
        episodes=3,
        image_size=64,
        recovery_fraction=0.34,
        progress=False,
    )
    with pytest.raises(ValueError, match="image_size: 32 -> 64"):
        C.collect(cfg)


@pytest.mark.skipif(
    not Path("/proc/self/stat").exists(),
    reason="a zombie is told apart by its /proc/<pid>/stat state; without /proc (macOS, Windows) "
    "_pid_alive falls back to os.kill, which cannot, as its docstring says",
)
def test_a_zombie_worker_counts_as_dead():
    """A killed worker lingers as a zombie until it is reaped; its temp files must still go."""
    assert C._pid_alive(os.getpid())
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and C._pid_alive(child.pid):
        time.sleep(0.01)  # exited but not reaped (no wait() yet): a zombie
    try:
        assert not C._pid_alive(child.pid)
        assert Path(f"/proc/{child.pid}").exists()  # still in the process table
    finally:
        child.wait()


def test_a_slot_that_used_up_its_seeds_is_skipped_until_more_attempts_are_allowed(
    tmp_path, monkeypatch
):
    tried = []
    real = C._Worker.run

    def run(self, slot):
        tried.append((slot.key, self.cfg.max_attempts))
        if slot.index == 1:  # this slot's expert never succeeds
            return {
                "slot": slot.key,
                "ok": False,
                "attempts": self.cfg.max_attempts,
                "files": [],
                "steps": 0,
                "seconds": 0.0,
            }
        return real(self, slot)

    monkeypatch.setattr(C._Worker, "run", run)
    cfg = C.CollectConfig(
        task="probe",
        objects="box",
        episodes=2,
        image_size=32,
        out=str(tmp_path / "ds"),
        max_attempts=3,
        progress=False,
    )
    first = C.collect(cfg)
    assert first.gave_up == ["box/xarm7/00001"] and first.new == 1
    tried.clear()
    again = C.collect(cfg)
    assert tried == [] and again.exhausted == ["box/xarm7/00001"] and not again.gave_up
    C.collect(dataclasses.replace(cfg, max_attempts=4))
    assert tried == [("box/xarm7/00001", 4)]


def test_dart_collection_executes_noisy_actions_and_records_the_expert_label(tmp_path):
    """DART: the env runs label + noise (translation only), the set keeps both, replay is exact,
    the same seed gives the same noise, and a window dataset can train on the label."""
    from vtbench.data.replay import replay_dataset
    from vtbench.data.torch_dataset import WindowDataset

    kw = dict(task="probe", objects="box", episodes=1, image_size=32, progress=False)
    runs = []
    for name in ("a", "b"):
        C.collect(C.CollectConfig(out=str(tmp_path / name), dart_noise=0.1, **kw))
        (path,) = store.episode_files(tmp_path / name)
        runs.append(episode_file.load_episode(path, state=False))
    ep = runs[0]
    executed, label = ep.streams["action"].data, ep.streams["expert_action"].data
    assert executed.shape == label.shape
    assert np.abs(executed[:, :3] - label[:, :3]).mean() > 0.02  # noise on the translation
    np.testing.assert_array_equal(executed[:, 3:], label[:, 3:])  # rotation, gripper as labelled
    np.testing.assert_array_equal(executed, runs[1].streams["action"].data)  # seeded
    assert ep.attrs["expert"]["dart_noise"] == 0.1
    (report,) = replay_dataset(tmp_path / "a", check=True, progress=False)
    assert report.passed and report.streams["expert_action"].equal
    ds = WindowDataset(tmp_path / "a", None, tactile_keys=(), normalize=False)
    on_label = WindowDataset(
        tmp_path / "a", None, tactile_keys=(), normalize=False, action_key="expert_action"
    )
    _, t = ds.samples[3]
    assert np.array_equal(on_label[3]["action"][0].numpy(), label[t])
    assert np.array_equal(ds[3]["action"][0].numpy(), executed[t])
    from vtbench.learning.trainer import action_spread  # the held-out error's reference

    np.testing.assert_allclose(action_spread(on_label), label.astype(np.float64).std(0))
    with pytest.raises(ValueError, match="--dart-noise"):
        WindowDataset(tmp_path / "a", None, tactile_keys=(), action_key="no_such_label")
    with pytest.raises(ValueError, match="dart_noise"):
        C.collect(C.CollectConfig(out=str(tmp_path / "c"), dart_noise=-1.0, **kw))
    # Gripper noise: the executed width command differs from the label, the rest as labelled.
    C.collect(C.CollectConfig(out=str(tmp_path / "g"), dart_gripper_noise=0.05, **kw))
    (path,) = store.episode_files(tmp_path / "g")
    ep = episode_file.load_episode(path, state=False)
    executed, label = ep.streams["action"].data, ep.streams["expert_action"].data
    assert np.abs(executed[:, 6] - label[:, 6]).mean() > 0.01
    np.testing.assert_array_equal(executed[:, :6], label[:, :6])
    assert ep.attrs["expert"]["dart_gripper_noise"] == 0.05
    (report,) = replay_dataset(tmp_path / "g", check=True, progress=False)
    assert report.passed and report.streams["expert_action"].equal


def test_a_set_collected_with_the_wrench_records_it_every_step_and_replays_it(tmp_path):
    """The wrist wrench (env kwarg ``wrench``) is a per-step stream: recorded with every control
    step, checked by verify (an episode whose env gave it may not lack it) and replayed exactly."""
    from vtbench.data.replay import replay_dataset

    kw = dict(task="probe", objects="box", episodes=1, image_size=32, progress=False)
    C.collect(C.CollectConfig(out=str(tmp_path / "w"), env_kwargs={"wrench": True}, **kw))
    (path,) = store.episode_files(tmp_path / "w")
    ep = episode_file.load_episode(path, state=False)
    wrench = ep.streams["wrench"].data
    assert wrench.shape == (ep.n_steps + 1, 6) and np.abs(wrench[:, 2]).max() > 0.5
    assert verify.verify_episode(path) == []
    (report,) = replay_dataset(tmp_path / "w", check=True, progress=False)
    assert report.passed and report.streams["wrench"].equal
    with h5py.File(path, "r+") as f:
        del f["streams/wrench"]
    assert "missing stream 'wrench'" in verify.verify_episode(path)
