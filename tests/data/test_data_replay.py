"""Replay from stored states: --check reproduces every stream bitwise; re-render another sensor."""

import h5py
import numpy as np

from vtbench.cli import main as cli
from vtbench.data import episode_file, store, verify
from vtbench.data.replay import replay_dataset, replay_perturbations


def test_replay_check_reproduces_streams_exactly(probe_dataset, capsys):
    reports = replay_dataset(probe_dataset, check=True, progress=False)
    assert len(reports) == 3
    for r in reports:
        assert r.passed, r.summary()
        for name in (
            "tactile_left",
            "tactile_right",
            "proprio",
            "privileged",
            "rgb_wrist",
            "contact",
            "normal_force",
            "reward",
        ):
            assert r.streams[name].equal and r.streams[name].max_abs_diff == 0.0
        assert r.states_equal == r.states > 100  # every simulator state bitwise, too
    assert cli(["data", "replay", str(probe_dataset), "--check", "--no-progress"]) == 0
    assert "OK: 3/3 episode(s) reproduced" in capsys.readouterr().out


def test_check_detects_a_changed_stream(dataset_copy):

    path = store.episode_files(dataset_copy)[0]
    with h5py.File(path, "r+") as f:
        d = f["streams/tactile_left/data"]
        x = d[5]
        x[0, 0, 2] += 1e-3
        d[5] = x
    (r,) = replay_dataset(dataset_copy, check=True, progress=False, limit=1)
    assert not r.passed and not r.streams["tactile_left"].equal
    assert r.streams["proprio"].equal


def test_rerender_with_another_sensor_and_camera(probe_dataset, tmp_path):
    out = tmp_path / "gs"
    assert (
        cli(
            [
                "data",
                "replay",
                str(probe_dataset),
                "--sensor",
                "gelsight_mini",
                "--image-size",
                "48",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert verify.verify_dataset(out).passed
    for src_path in store.episode_files(probe_dataset):
        rel = src_path.relative_to(probe_dataset)
        src, new = episode_file.load_episode(src_path), episode_file.load_episode(out / rel)
        n = src.n_steps
        assert new.n_steps == n
        assert new.attrs["sensor_spec"]["name"] == "gelsight_mini"
        assert new.streams["tactile_left"].data.shape[1:] == (9, 7, 3)
        # 25 Hz on the 60 Hz control grid: fields two or three steps apart, 25 a second.
        steps = new.streams["tactile_left"].step
        assert set(np.diff(steps).tolist()) <= {2, 3}
        assert len(steps) == verify.expected_publications(n, 1 / 60, 25.0)
        assert new.streams["rgb_wrist"].data.shape[1:] == (48, 48, 3)
        assert len(new.streams["rgb_wrist"]) == len(src.streams["rgb_wrist"])
        assert np.array_equal(new.streams["action"].data, src.streams["action"].data)
        assert np.array_equal(new.state, src.state)  # the anchors
        assert new.attrs["replayed_from"]["overrides"] == {
            "sensor": "gelsight_mini",
            "image_size": 48,
        }
        # The trajectory is the recorded one: proprioception barely moves.
        assert np.abs(new.streams["proprio"].data - src.streams["proprio"].data).max() < 5e-3
        assert (
            src.attrs["perturbations_applied"] == []
            or new.attrs["perturbations_applied"][0]["step"]
            == src.attrs["perturbations_applied"][0]["step"]
        )
    assert "probe/gelsight_mini" in store.load_dataset_meta(out)["tactile_bands"]
    # The re-rendered dataset reproduces itself.
    assert all(r.passed for r in replay_dataset(out, check=True, progress=False, limit=1))


def test_replay_perturbations_keep_order_and_trigger_step():
    req = [
        {"kind": "push", "force": [1, 0, 0], "after_contact_steps": 30, "duration_s": 0.2},
        {
            "kind": "vertical_displacement",
            "distance_m": 0.02,
            "direction": "random",
            "after_contact_steps": 10,
            "duration_s": 0.1,
        },
    ]
    applied = [
        {**req[1], "direction": "up", "body": 3, "at_step": None, "step": 40},
        {**req[0], "body": 3, "at_step": None, "step": 77},
    ]
    out = replay_perturbations(req, applied)
    assert [p["kind"] for p in out] == ["push", "vertical_displacement"]
    assert [p["at_step"] for p in out] == [77, 40]
    assert out[1]["direction"] == "random"  # redrawn from the same generator
    assert all(p["after_contact_steps"] is None for p in out)
    assert replay_perturbations(req, applied[:1]) == [out[1]]  # one never triggered
