"""Minari and LeRobotDataset v3 exports read back with their readers (minari, pyarrow, OpenCV)."""

import json

import h5py  # noqa: F401  (a declared dependency: fail, never skip)
import numpy as np
import pytest

from vtbench.cli import main as cli
from vtbench.data import episode_file, store


def test_minari_export_loads(probe_dataset, tmp_path):
    import minari  # noqa: F401  (test extra)

    from vtbench.data.export import load_minari

    out = tmp_path / "minari"
    assert cli(["data", "export", str(probe_dataset), "--format", "minari", "--out", str(out)]) == 0
    ds = load_minari(out, "vtbench/probe-expert-v0")
    eps = [episode_file.load_episode(p) for p in store.episode_files(probe_dataset)]
    assert ds.total_episodes == 3 and ds.total_steps == sum(e.n_steps for e in eps)
    for m, e in zip(ds.iterate_episodes(), eps, strict=True):
        n = e.n_steps
        assert m.actions.shape == (n, 7) and np.array_equal(m.actions, e.streams["action"].data)
        assert m.observations["tactile_left"].shape == (n + 1, 35, 20, 3)
        assert np.allclose(m.observations["proprio"], e.streams["proprio"].data)
        assert np.allclose(m.rewards, e.streams["reward"].data)
        assert bool(m.terminations[-1]) == e.outcome["terminated"]
        assert "recovery" in m.infos
    assert ds.spec.env_spec.id == "VT-Probe-v0"
    assert "rgb_wrist" not in ds.observation_space.spaces  # images only on request


def test_lerobot_export_is_well_formed(probe_dataset, tmp_path):
    import cv2
    import pyarrow.parquet as pq

    out = tmp_path / "lerobot"
    assert (
        cli(["data", "export", str(probe_dataset), "--format", "lerobot", "--out", str(out)]) == 0
    )
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 15
    eps = [episode_file.load_episode(p) for p in store.episode_files(probe_dataset)]
    frames = [len(range(0, e.n_steps, 4)) for e in eps]
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(frames)
    feats = info["features"]
    assert feats["observation.tactile_left"]["shape"] == [4, 35, 20, 3]
    assert feats["observation.state"]["shape"] == [10] and feats["action"]["shape"] == [7]
    assert feats["observation.images.wrist"]["dtype"] == "video"
    data_file = out / info["data_path"].format(chunk_index=0, file_index=0)
    table = pq.read_table(data_file)
    assert table.num_rows == sum(frames)
    for col in (
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "observation.state",
        "action",
        "observation.tactile_left",
        "next.done",
    ):
        assert col in table.column_names
    assert table.column("index").to_pylist() == list(range(sum(frames)))
    meta_eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [m["length"] for m in meta_eps] == frames
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pylist()
    assert tasks[0]["task_index"] == 0
    stats = json.loads((out / "meta/stats.json").read_text())
    assert {"observation.state", "action", "observation.tactile_left"} <= set(stats)
    # Frame j of episode 1: step 4j; its tactile window holds steps 4j-3 .. 4j.
    e, m = eps[1], meta_eps[1]
    j = 5
    row = m["dataset_from_index"] + j
    tac = np.array(table.column("observation.tactile_left")[row].as_py(), np.float32)
    assert tac.shape == (4, 35, 20, 3)
    assert np.array_equal(tac, e.streams["tactile_left"].data[4 * j - 3 : 4 * j + 1])
    state = np.array(table.column("observation.state")[row].as_py(), np.float32)
    assert np.array_equal(state, e.streams["proprio"].data[4 * j])
    assert table.column("timestamp")[row].as_py() == pytest.approx(j / 15)
    # The video holds every 15 Hz frame of every episode, at 15 fps.
    video = out / info["video_path"].format(
        video_key="observation.images.wrist", chunk_index=0, file_index=0
    )
    cap = cv2.VideoCapture(str(video))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(15)
    decoded = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        decoded.append(cv2.cvtColor(f, cv2.COLOR_BGR2RGB))
    cap.release()
    assert len(decoded) == sum(frames) and decoded[0].shape == (32, 32, 3)
    t0 = m["videos/observation.images.wrist/from_timestamp"]
    k = round(t0 * 15) + j
    err = np.abs(decoded[k].astype(float) - e.streams["rgb_wrist"].data[j].astype(float)).mean()
    assert err < 12  # lossy codec, same picture


def test_stats_command_writes_figure_and_csv(probe_dataset, tmp_path, capsys):
    out = tmp_path / "stats"
    assert cli(["data", "stats", str(probe_dataset), "--out", str(out)]) == 0
    assert (out / "stats.png").stat().st_size > 10_000
    lines = (out / "stats.csv").read_text().splitlines()
    assert lines[0].startswith("task,trajectories") and lines[1].startswith("probe,3")
    stats = json.loads((out / "stats.json").read_text())
    f = stats["families"]["probe"]
    assert 0 < f["contact_ratio_mean"] < 1
    assert sum(f["contact_area_deciles"]) == pytest.approx(1.0)
    assert sum(f["force_intensity_deciles"]) == pytest.approx(1.0)
    assert stats["embedding"]["method"] == "pca" and len(stats["embedding"]["points"]) > 3
    assert "probe: 3 trajectories" in capsys.readouterr().out
