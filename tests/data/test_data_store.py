"""The native store: atomic episode writes, verification, index rebuild, multi-rate layout."""

import json
import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from vtbench import atomic
from vtbench.cli import main as cli
from vtbench.data import episode_file, store, verify

CRASH_SCRIPT = textwrap.dedent(
    """
    import os, sys
    import numpy as np
    from vtbench.data import episode_file

    def crash(f, episode):  # dies with the temporary file half written
        f.create_group("streams").create_dataset("proprio", data=np.zeros((1000, 10)))
        f.flush()
        os._exit(3)

    episode_file._write_into = crash
    ep = episode_file.Episode({"format": episode_file.FORMAT}, {}, np.zeros((2, 4)))
    episode_file.write_episode(sys.argv[1], ep)
    """
)


def test_crash_mid_episode_leaves_dataset_readable(dataset_copy):
    target = dataset_copy / "episodes" / "box" / "xarm7" / "00003.h5"
    before = {p.name for p in store.episode_files(dataset_copy)}
    proc = subprocess.run([sys.executable, "-c", CRASH_SCRIPT, str(target)], check=False)
    assert proc.returncode == 3
    temps = store.temp_files(dataset_copy)
    assert len(temps) == 1 and temps[0].name.startswith("00003.h5.tmp-")
    assert not target.exists()  # never renamed: the episode does not exist
    assert {p.name for p in store.episode_files(dataset_copy)} == before
    report = verify.verify_dataset(dataset_copy)
    assert report.passed, list(report.lines())
    assert report.checked == 3 and len(report.ignored_temp) == 1
    assert len(store.rebuild_index(dataset_copy)) == 3
    # A resumed collection removes the dead process's temporary file.
    from vtbench.data.collect import remove_stale_temp_files

    assert remove_stale_temp_files(dataset_copy) == temps
    assert not store.temp_files(dataset_copy)


def test_write_failure_removes_temp_file(tmp_path, monkeypatch):
    def boom(f, episode):
        raise RuntimeError("disk full")

    monkeypatch.setattr(episode_file, "_write_into", boom)
    with pytest.raises(RuntimeError):
        episode_file.write_episode(tmp_path / "e.h5", episode_file.Episode({}, {}))
    assert list(tmp_path.iterdir()) == []


def test_verify_names_truncated_and_corrupted_files(dataset_copy, capsys):
    files = store.episode_files(dataset_copy)
    truncated, corrupted, good = files[0], files[1], files[2]
    size = truncated.stat().st_size
    with open(truncated, "r+b") as fh:
        fh.truncate(size // 2)
    with open(corrupted, "r+b") as fh:  # flip bytes in the middle of the data
        fh.seek(corrupted.stat().st_size // 2)
        chunk = fh.read(64)
        fh.seek(corrupted.stat().st_size // 2)
        fh.write(bytes(b ^ 0xFF for b in chunk))
    report = verify.verify_dataset(dataset_copy)
    rel = lambda p: p.relative_to(dataset_copy).as_posix()  # noqa: E731
    assert set(report.problems) == {rel(truncated), rel(corrupted)}
    assert rel(good) in report.ok
    # Even without the index's checksums the HDF5 chunk checksums catch the flipped bytes.
    assert set(verify.verify_dataset(dataset_copy, checksums=False).problems) == {
        rel(truncated),
        rel(corrupted),
    }
    assert cli(["data", "verify", str(dataset_copy)]) == 1
    out = capsys.readouterr().out
    assert f"CORRUPT {rel(truncated)}" in out and f"CORRUPT {rel(corrupted)}" in out
    assert "FAILED" in out


def test_verify_passes_and_cli_exit_zero(probe_dataset, capsys):
    assert cli(["data", "verify", str(probe_dataset)]) == 0
    assert "OK: 3 file(s)" in capsys.readouterr().out


def test_verify_reports_missing_stream_and_length_mismatch(dataset_copy):
    path = store.episode_files(dataset_copy)[0]
    with h5py.File(path, "r+") as f:
        del f["streams/action"]
        ts = f["streams/proprio/timestamps"][()]
        del f["streams/proprio/timestamps"]
        f["streams/proprio"].create_dataset("timestamps", data=ts[:-3])
    probs = verify.verify_episode(path)
    assert any("missing stream 'action'" in p for p in probs)
    assert any("'proprio': lengths differ" in p for p in probs)


def test_index_is_rebuilt_from_files(dataset_copy):
    (dataset_copy / store.INDEX_NAME).unlink()
    entries = store.rebuild_index(dataset_copy)
    assert [e["file"] for e in entries] == [
        p.relative_to(dataset_copy).as_posix() for p in store.episode_files(dataset_copy)
    ]
    assert all(e["sha256"] == episode_file.sha256_file(dataset_copy / e["file"]) for e in entries)
    assert cli(["data", "index", str(dataset_copy)]) == 0
    # A torn last line (a crash during an append) is tolerated.
    with open(dataset_copy / store.INDEX_NAME, "a") as fh:
        fh.write('{"file": "episodes/x.h5", "sha')
    assert len(store.load_index(dataset_copy)) == 3


def test_multi_rate_layout_and_metadata(probe_dataset):
    ep = episode_file.load_episode(store.episode_files(probe_dataset)[0])
    n = ep.n_steps
    a = ep.attrs
    assert a["env_id"] == "VT-Probe-v0" and a["env_version"] == 0 and a["task"] == "probe"
    assert a["embodiment"] == "xarm7" and a["env_kwargs"]["indenter"] == "box"
    assert a["sensor_spec"]["name"] == "xense" and a["sensor_spec"]["rate_hz"] == 60.0
    assert {"vtbench", "git_commit", "mujoco"} <= set(a["provenance"])
    assert {"success", "fail", "progress", "steps"} <= set(a["outcome"])
    assert a["outcome"]["steps"] == n and a["outcome"]["success"] is True
    assert isinstance(a["seed"], int) and "perturbations_applied" in a
    # 60 Hz streams, 15 Hz images, tactile at the sensor rate (xense: 60 Hz).
    assert len(ep.streams["proprio"]) == n + 1 and len(ep.streams["action"]) == n
    assert len(ep.streams["tactile_left"]) == n + 1
    rgb = ep.streams["rgb_wrist"]
    assert len(rgb) == n // 4 + 1 and np.all(rgb.step % 4 == 0)
    assert np.allclose(np.diff(rgb.timestamps), 4 / 60)
    assert np.allclose(ep.streams["proprio"].timestamps, np.arange(n + 1) / 60)
    assert ep.state.shape == (n + 1, ep.state_attrs["size"])
    import mujoco

    assert ep.state_attrs["spec"] == int(mujoco.mjtState.mjSTATE_INTEGRATION)
    # Every dataset is chunked, compressed and checksummed.
    with h5py.File(ep.path) as f:
        ds = f["streams/tactile_left/data"]
        assert ds.compression == "gzip" and ds.fletcher32 and ds.chunks[0] == 16
    meta = json.loads((probe_dataset / store.DATASET_META).read_text())
    assert meta["collection"]["task"] == "probe"


def test_no_image_at_control_rate(probe_dataset):
    for path in store.episode_files(probe_dataset):
        with h5py.File(path) as f:
            n = int(f.attrs["n_steps"])
            assert f["streams/rgb_wrist/data"].shape[0] == n // 4 + 1 < n


def test_tmp_names_are_ignored_by_readers(tmp_path):
    ep_dir = tmp_path / store.EPISODES_DIR
    ep_dir.mkdir()
    (ep_dir / f"a.h5{atomic.TMP_MARK}{os.getpid()}-00").write_bytes(b"partial")
    assert store.episode_files(tmp_path) == []
    assert verify.verify_dataset(tmp_path).passed
