"""Training windows: 2 visual frames, 8 tactile frames, 2 proprio samples, 6 actions at 15 Hz."""

import json

import h5py  # a declared dependency: fail, never skip
import numpy as np
import pytest
import torch

from vtbench.data import episode_file, store
from vtbench.data import torch_dataset as T


def test_window_shapes_and_rates(probe_dataset):
    ds = T.WindowDataset(probe_dataset, split=None, normalize=False)
    eps = [episode_file.load_episode(p) for p in ds.files]
    assert len(ds) == sum(len(range(0, e.n_steps, 4)) for e in eps)
    idx = next(i for i, (e, t) in enumerate(ds.samples) if t == 40)
    s = ds[idx]
    assert s["rgb_wrist"].shape == (2, 3, 32, 32) and s["rgb_wrist"].dtype == torch.float32
    assert s["tactile_left"].shape == (8, 35, 20, 3) and s["tactile_right"].shape == (8, 35, 20, 3)
    assert s["proprio"].shape == (2, 10) and s["action"].shape == (6, 7)
    assert s["visual_steps"].tolist() == [36, 40]  # current and previous 15 Hz frame
    assert s["tactile_steps"].tolist() == list(range(33, 41))  # the 8 frames of that window
    assert s["proprio_steps"].tolist() == [36, 40]
    assert s["action_steps"].tolist() == [40, 44, 48, 52, 56, 60]  # 6 actions at 15 Hz
    ep = eps[int(s["episode"])]
    assert np.array_equal(s["tactile_left"].numpy(), ep.streams["tactile_left"].data[33:41])
    assert np.array_equal(s["proprio"].numpy(), ep.streams["proprio"].data[[36, 40]])
    assert np.array_equal(s["action"].numpy(), ep.streams["action"].data[40:61:4])
    rgb = ep.streams["rgb_wrist"]
    assert np.allclose(s["rgb_wrist"][1].permute(1, 2, 0).numpy() * 255, rgb.data[10])
    # The first window repeats the earliest samples; the last pads its action chunk.
    first = ds[0]
    assert first["visual_steps"].tolist() == [0, 0] and first["tactile_steps"].tolist() == [0] * 8
    last = ds[len(ds) - 1]
    n = eps[-1].n_steps
    pad = last["action_steps"].numpy() > n - 1
    assert pad.any() and np.array_equal(last["action_is_pad"].numpy(), pad)
    assert "recovery" in s and s["recovery"].shape == (8,)


def test_control_rate_chunks_carry_the_touch_observed_at_each_action(probe_dataset):
    """RDP's decoder windows: 24 actions at 60 Hz and the fields observed when each was sent."""
    ds = T.WindowDataset(
        probe_dataset, None, normalize=False, action_chunk=24, chunk_hz=60, tactile_at_actions=True
    )
    idx = next(i for i, (e, t) in enumerate(ds.samples) if t == 40)
    s = ds[idx]
    ep = episode_file.load_episode(ds.files[int(s["episode"])])
    assert s["action_steps"].tolist() == list(range(40, 64))
    for side in ("left", "right"):
        touch = s[f"tactile_{side}{T.AT_ACTIONS}"]
        assert touch.shape == (24, 35, 20, 3)
        expect = ep.streams[f"tactile_{side}"].at(np.arange(40, 64))
        assert np.array_equal(touch.numpy(), expect)
    last = ds[len(ds) - 1]
    n = ds.lengths[-1]
    held = ds.episodes[-1].streams["tactile_left"].at(np.array([n - 1]))[0]
    assert np.array_equal(last[f"tactile_left{T.AT_ACTIONS}"][-1].numpy(), held)


def test_dataloader_batches(probe_dataset):
    ds = T.WindowDataset(probe_dataset, split=None)
    # Forked workers share the parent's in-memory episodes.
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=2)
    batch = next(iter(loader))
    assert batch["tactile_left"].shape == (4, 8, 35, 20, 3) and batch["action"].shape == (4, 6, 7)
    assert batch["action"].min() >= -1.0 and batch["action"].max() <= 1.0


def hdf5_window(ds, idx):
    """Window ``idx`` of ``ds`` read from its HDF5 file, the way the loader once read every window."""
    i, t = ds.samples[idx]
    n = ds.lengths[i]
    out = {"episode": np.array(i), "anchor_step": np.array(t)}
    with h5py.File(ds.files[i], "r") as f:

        def at(key, steps):
            rows = np.maximum(np.searchsorted(f["streams"][key]["step"][()], steps, "right") - 1, 0)
            uniq, inverse = np.unique(rows, return_inverse=True)
            return f["streams"][key]["data"][uniq][inverse]

        vsteps, tsteps = ds.steps("visual", t, n), ds.steps("tactile", t, n)
        psteps, asteps = ds.steps("proprio", t, n), ds.steps("action", t, n)
        for key in ds.visual_keys:
            if key in f["streams"]:
                img = np.ascontiguousarray(at(key, vsteps).transpose(0, 3, 1, 2))
                out[key] = img.astype(np.float32) / 255.0
        for key in ds.tactile_keys:
            if key in f["streams"]:
                x = at(key, tsteps)
                out[key] = x if ds.normalizer is None else ds.normalizer.standardize(key, x)
        p = at(ds.proprio_key, psteps)
        out[ds.proprio_key] = p if ds.normalizer is None else ds.normalizer.minmax("proprio", p)
        uniq, inverse = np.unique(np.minimum(asteps, n - 1), return_inverse=True)
        a = f["streams"]["action"]["data"][uniq][inverse]
        width = at(ds.proprio_key, np.array([t]))[0, T.GRIPPER_PROPRIO]
        out["action"] = a if ds.normalizer is None else ds.normalizer.normalize_action(a, width)
        out["action_is_pad"] = asteps > n - 1
        out[T.GRIPPER_WIDTH_KEY] = np.array(width, np.float32)
        for name in ("out_of_band", "recovery"):
            if name in f.get("labels", {}):
                out[name] = f["labels"][name][()][tsteps].astype(np.bool_)
    for name, steps in (("visual", vsteps), ("tactile", tsteps), ("proprio", psteps)):
        out[f"{name}_steps"] = steps.astype(np.int64)
    out["action_steps"] = asteps.astype(np.int64)
    return out


@pytest.mark.parametrize("normalize", [False, True])
def test_windows_from_memory_match_hdf5_reads_bitwise(probe_dataset, normalize):
    ds = T.WindowDataset(probe_dataset, split=None, normalize=normalize)
    assert ds.episodes[0].streams["rgb_wrist"].data.dtype == np.uint8  # held compact
    for idx in range(len(ds)):
        got, want = ds[idx], hdf5_window(ds, idx)
        assert got.keys() == want.keys()
        for key, x in got.items():
            y = np.asarray(want[key])
            assert (x.numpy().dtype, x.shape) == (y.dtype, y.shape), key
            assert x.numpy().tobytes() == y.tobytes(), (idx, key)


def test_normalisation_stats_saved_and_reused(dataset_copy, monkeypatch):
    stats_file = dataset_copy / T.STATS_NAME
    stats_file.unlink(missing_ok=True)  # another test may have normalised the session dataset
    ds = T.WindowDataset(dataset_copy, split=None)
    assert ds.stats_source == "computed" and stats_file.exists()
    saved = json.loads(stats_file.read_text())
    assert set(saved["stats"]) >= {"action", "proprio", "tactile_left", "tactile_right"}
    assert len(saved["stats"]["tactile_left"]["mean"]) == 3
    assert saved["stats"]["action"]["min"] == ds.stats["action"]["min"]

    def no_recompute(*a, **k):
        raise AssertionError("statistics recomputed instead of reused")

    monkeypatch.setattr(T, "compute_stats", no_recompute)
    again = T.WindowDataset(dataset_copy, split=None)
    assert again.stats_source == "loaded" and again.stats == ds.stats
    test = T.WindowDataset(dataset_copy, split=None, stats_path=stats_file)
    assert test.stats_source == "given"
    # Normalised actions / proprio lie in [-1, 1]; tactile is standardised; inverses hold.
    raw = T.WindowDataset(dataset_copy, split=None, normalize=False)
    for i in (0, len(ds) // 2, len(ds) - 1):
        a, r = ds[i], raw[i]
        assert a["action"].abs().max() <= 1.0 + 1e-6 and a["proprio"].abs().max() <= 1.0 + 1e-6
        back = ds.normalizer.unnormalize_action(a["action"].numpy())
        const = np.array(ds.stats["action"]["max"]) == np.array(ds.stats["action"]["min"])
        assert np.allclose(back[:, ~const], r["action"].numpy()[:, ~const], atol=1e-5)
        m = np.array(ds.stats["tactile_left"]["mean"], np.float32)
        sd = np.array(ds.stats["tactile_left"]["std"], np.float32)
        assert np.allclose(a["tactile_left"].numpy() * sd + m, r["tactile_left"].numpy(), atol=1e-5)
    # New episode files change the fingerprint: the stats are recomputed then.
    monkeypatch.undo()
    src = store.episode_files(dataset_copy)[0]
    name = next(
        f"episodes/box/xarm7/{i:05d}.h5"
        for i in range(3, 100)
        if T.split_of(f"episodes/box/xarm7/{i:05d}.h5", 0.1) == "train"
    )
    (dataset_copy / name).write_bytes(src.read_bytes())
    with pytest.warns(UserWarning, match="recomputing"):
        assert T.WindowDataset(dataset_copy, split=None).stats_source == "computed"


def test_statistics_cover_every_tactile_stream_whichever_keys_asked_first(dataset_copy):
    """A dataset built for one pad first must not leave the saved statistics without the other:
    a later two-pad dataset (DP+tactile) would find no statistics of it."""
    stats_file = dataset_copy / T.STATS_NAME
    stats_file.unlink(missing_ok=True)
    left = T.WindowDataset(dataset_copy, split=None, tactile_keys=("tactile_left",))
    assert left.stats_source == "computed"
    assert {"tactile_left", "tactile_right"} <= set(left.stats)
    both = T.WindowDataset(dataset_copy, split=None)
    assert both.stats_source == "loaded" and both.stats == left.stats
    # A file written by an older vtbench for fewer keys is recomputed, with a warning.
    saved = json.loads(stats_file.read_text())
    del saved["stats"]["tactile_right"]
    stats_file.write_text(json.dumps(saved))
    with pytest.warns(UserWarning, match=r"no statistics of \['tactile_right'\]"):
        again = T.WindowDataset(dataset_copy, split=None)
    assert again.stats_source == "computed" and again.stats == left.stats


def test_split_is_deterministic(probe_dataset):
    files = [p.relative_to(probe_dataset).as_posix() for p in store.episode_files(probe_dataset)]
    assert [T.split_of(f, 0.1) for f in files] == [T.split_of(f, 0.1) for f in files]
    assert T.split_of("x", 0.0) == "train" and T.split_of("x", 1.0) == "test"


def test_a_view_without_images_gives_the_same_windows_without_camera_frames(probe_dataset):
    import torch

    from vtbench.data.torch_dataset import WindowDataset

    ds = WindowDataset(probe_dataset, None)
    view = ds.without_images()
    full, light = ds[4], view[4]
    assert "rgb_wrist" in full and "rgb_wrist" not in light and ds.visual_keys == ("rgb_wrist",)
    assert set(full) - set(light) == {"rgb_wrist"}
    assert all(torch.equal(full[k], light[k]) for k in light)


def test_relative_gripper_commands_are_offsets_from_the_measured_width(probe_dataset):
    """With ``relative_gripper`` the chunk's width commands are learned relative to the finger
    width measured at the anchor, mapped with the offsets' quantile range over the chunk's own
    lags (beyond it clipped), and un-normalising with that width gives the recorded commands
    back wherever they lie in the range."""
    ds = T.WindowDataset(probe_dataset, split=None, relative_gripper=True)
    absolute = T.WindowDataset(probe_dataset, split=None)
    lo, hi = (ds.stats[T.GRIPPER_OFFSET][k][0] for k in ("min", "max"))
    lags = ds.strides["action"] * np.arange(ds.counts["action"])
    assert ds.stats[T.GRIPPER_OFFSET] == T.gripper_offset_range(ds.stats, lags)
    assert lo <= 0.0 <= hi
    g = T.GRIPPER_ACTION
    inside = 0
    for idx in range(0, len(ds), 7):
        sample, plain = ds[idx], absolute[idx]
        width = float(sample[T.GRIPPER_WIDTH_KEY])
        raw = absolute.normalizer.unnormalize_action(plain["action"].numpy())
        offset = raw[:, g] - (2.0 * width - 1.0)
        expected = 2.0 * (offset - lo) / (hi - lo) - 1.0 if hi > lo else 0.0 * offset
        np.testing.assert_allclose(
            sample["action"][:, g].numpy(), np.clip(expected, -1.0, 1.0), atol=1e-5
        )
        np.testing.assert_allclose(sample["action"][:, :g], plain["action"][:, :g])
        back = ds.normalizer.unnormalize_action(sample["action"].numpy(), width)
        ok = (offset >= lo - 1e-6) & (offset <= hi + 1e-6)
        inside += int(ok.sum())
        np.testing.assert_allclose(back[ok], raw[ok], atol=1e-5)
    assert inside > 0
    with pytest.raises(ValueError, match="relative to the measured finger width"):
        ds.normalizer.unnormalize_action(ds[0]["action"].numpy())


def test_the_gripper_offset_range_is_a_quantile_range_over_the_chunks_lags():
    """A chunk's range is the union of its lags' quantile ranges, so a longer chunk's range
    holds a shorter one's, and a rare swing of the fingers does not widen it."""
    t = np.arange(400)
    actions = np.zeros((400, 7))
    actions[:, T.GRIPPER_ACTION] = -0.02 + 0.01 * np.sin(t / 7.0)  # a steady squeeze
    actions[200, T.GRIPPER_ACTION] = -1.0  # one command far outside it
    proprio = np.full((401, 10), 0.5)  # width 0.5: base 0 in action units
    stats = {
        T.GRIPPER_OFFSET_BY_LAG: {
            "low": [
                float(np.quantile(x, T.GRIPPER_OFFSET_QUANTILE))
                for x in T.gripper_offsets(actions, proprio)
            ],
            "high": [
                float(np.quantile(x, 1 - T.GRIPPER_OFFSET_QUANTILE))
                for x in T.gripper_offsets(actions, proprio)
            ],
        }
    }
    short = T.gripper_offset_range(stats, [0, 4])
    long = T.gripper_offset_range(stats, 4 * np.arange(20))
    assert long["min"][0] <= short["min"][0] and long["max"][0] >= short["max"][0]
    assert -0.031 < short["min"][0] < -0.02 and short["max"][0] == 0.0
    assert long["lags"] == list(range(0, 80, 4))
    with pytest.raises(KeyError, match="recomputed"):
        T.gripper_offset_range({}, [0])


def test_gripper_offsets_cover_every_lag_up_to_the_longest_chunk():
    actions = np.zeros((200, 7))
    actions[:, T.GRIPPER_ACTION] = np.linspace(-1.0, 1.0, 200)
    proprio = np.zeros((201, 10))
    proprio[:, T.GRIPPER_PROPRIO] = np.linspace(0.0, 1.0, 201)
    off = T.gripper_offsets(actions, proprio)
    assert len(off) == T.GRIPPER_OFFSET_HORIZON + 1
    base = 2.0 * proprio[:200, T.GRIPPER_PROPRIO] - 1.0
    cmd = actions[:, T.GRIPPER_ACTION]
    for d in (0, 1, 17, T.GRIPPER_OFFSET_HORIZON):
        np.testing.assert_allclose(off[d], [cmd[t + d] - base[t] for t in range(200 - d)])
    assert len(T.gripper_offsets(actions[:10], proprio[:11])) == 10  # a short episode: lags < 10
