"""The diffusion-policy path end to end on a tiny model: training, resume, checkpoints, running."""

import dataclasses
from typing import ClassVar

import gymnasium as gym
import numpy as np
import pytest
import torch

from vtbench.agents.checkpoint import CheckpointError, CheckpointMismatchError
from vtbench.agents.protocol import episode_spec
from vtbench.agents.runtime import ObservationHistory
from vtbench.data.episode_file import load_episode
from vtbench.data.torch_dataset import WindowDataset
from vtbench.learning.agent import DiffusionPolicyAgent
from vtbench.learning.config import (
    ImageEncoderConfig,
    MLPConfig,
    PCAConfig,
    UNetConfig,
)
from vtbench.learning.policy import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    ObservationConfig,
    ObservationShapes,
    window_to_batch,
)
from vtbench.learning.trainer import STATE_NAME, TrainConfig, Trainer

TINY = DiffusionPolicyConfig(
    observation=ObservationConfig(tactile_keys=("tactile_left", "tactile_right")),
    image=ImageEncoderConfig(width=8, blocks=(1, 1), keypoints=8, out_dim=16, image_size=32),
    pca=PCAConfig(components=4),
    proprio=MLPConfig(hidden=(16,), out_dim=8),
    unet=UNetConfig(down_dims=(16, 32), step_embed_dim=16),
)


class TinyAgent(DiffusionPolicyAgent):
    """A tiny diffusion policy for the tests."""

    name = "tiny"
    policy_config = TINY
    train_config = TrainConfig(
        steps=20, batch_size=8, checkpoint_every=10, eval_every=10, eval_windows=8
    )


def train(data, out, **kw):
    with pytest.warns(UserWarning, match="no held-out"):
        return TinyAgent.train("probe", data, out, progress=False, **kw)


@pytest.fixture(scope="module")
def trained(probe_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_run")
    summary = train(probe_dataset, out)
    return out, summary


def test_training_writes_curves_model_and_held_out_error(trained):
    out, summary = trained
    for name in ("state.pt", "model.pt", "model.pt.sha256", "loss.csv", "loss.png", "eval.csv"):
        assert (out / name).is_file(), name
    assert summary["steps"] == 20
    rows = (out / "eval.csv").read_text().splitlines()
    assert rows[0] == "step,dim,rmse,spread"
    assert {r.split(",")[1] for r in rows[1:]} == {"x", "y", "z", "roll", "pitch", "yaw", "gripper"}
    assert len((out / "loss.csv").read_text().splitlines()) == 21


def test_same_seed_gives_the_same_first_losses(probe_dataset, tmp_path):
    a = train(probe_dataset, tmp_path / "a")
    b = train(probe_dataset, tmp_path / "b")
    la = (tmp_path / "a" / "loss.csv").read_text()
    assert la == (tmp_path / "b" / "loss.csv").read_text()
    c = train(probe_dataset, tmp_path / "c", seed=1)
    assert (tmp_path / "c" / "loss.csv").read_text() != la
    assert a["final_loss"] == b["final_loss"] != c["final_loss"]


def test_interrupted_training_resumes_to_the_same_weights(probe_dataset, trained, monkeypatch):
    out_full, _ = trained
    out = out_full.parent / "interrupted"
    original = Trainer.train_step

    def stop_at_13(self):
        if self.step == 13:
            raise KeyboardInterrupt("signal 15")
        return original(self)

    monkeypatch.setattr(Trainer, "train_step", stop_at_13)
    with pytest.raises(KeyboardInterrupt):
        train(probe_dataset, out)
    monkeypatch.setattr(Trainer, "train_step", original)
    with pytest.raises(FileExistsError, match="--resume"):
        train(probe_dataset, out)
    summary = train(probe_dataset, out, resume=True)
    assert summary["steps"] == 20
    assert (out / "loss.csv").read_text() == (out_full / "loss.csv").read_text()
    a = torch.load(out / STATE_NAME, weights_only=True)["state_dict"]["ema"]
    b = torch.load(out_full / STATE_NAME, weights_only=True)["state_dict"]["ema"]
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_runtime_window_becomes_exactly_the_training_sample(probe_dataset):
    keys = TINY.observation
    ds = WindowDataset(probe_dataset, None, tactile_keys=keys.tactile_keys)
    ep = load_episode(ds.files[0], state=False)
    history = ObservationHistory(visual_stride=ds.camera_every)
    anchor = 3 * ds.camera_every
    for step in range(anchor + 1):
        history.push({k: ep.streams[k].at(step) for k in keys.keys})
    batch = window_to_batch(history.window(), keys, ds.normalizer)
    sample = ds[next(i for i, s in enumerate(ds.samples) if s == (0, anchor))]
    for key in keys.keys:
        assert torch.equal(batch[key][0], sample[key]), key


def make_env(**kw):
    return gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=32, **kw)


def run_actions(agent, env, seed, steps=12):
    obs, _ = env.reset(seed=seed)
    agent.reset(episode_spec(env), seed)
    actions = []
    for _ in range(steps):
        a = agent.act(obs)
        actions.append(a)
        obs, *_ = env.step(a)
    return np.stack(actions)


def test_evaluating_a_checkpoint_is_deterministic(trained):
    out, _ = trained
    agent = TinyAgent(checkpoint=out / "model.pt")
    assert agent.env_kwargs == {"obs_mode": "rgb_tactile", "image_size": 32}
    assert set(agent.features) == {"rgb_wrist", "tactile_left", "tactile_right", "proprio"}
    env = make_env()
    first = run_actions(agent, env, 7)
    assert np.array_equal(first, run_actions(TinyAgent(checkpoint=out / "model.pt"), env, 7))
    assert not np.array_equal(first, run_actions(agent, env, 8))
    assert agent.plans == 3  # 12 control steps, one plan every 4
    env.close()


def test_a_checkpoint_for_another_sensor_or_family_is_refused_at_reset(trained):
    out, _ = trained
    agent = TinyAgent(checkpoint=out / "model.pt")
    env = make_env(sensor="gelsight_mini")
    with pytest.raises(
        CheckpointMismatchError, match=r"sensor 'xense' \(requested 'gelsight_mini'\)"
    ):
        agent.reset(episode_spec(env), 0)
    env.close()
    env = gym.make("VT-Grasp-v0", obs_mode="rgb_tactile", image_size=32)
    with pytest.raises(CheckpointMismatchError, match="no checkpoint for task family 'grasp'"):
        agent.reset(episode_spec(env), 0)
    env.close()


class TinyVisionAgent(TinyAgent):
    """The tiny policy without touch (as DP is to DP+tactile)."""

    name = "tiny_vision"
    policy_config = dataclasses.replace(TINY, observation=ObservationConfig())


def test_a_transfer_evaluation_lifts_the_context_check_only_where_the_model_can_run(
    trained, probe_dataset, tmp_path
):
    from vtbench.eval.protocols import build_work_list
    from vtbench.eval.runner import run_episode

    out, _ = trained
    with pytest.warns(UserWarning, match="no held-out"):
        TinyVisionAgent.train("probe", probe_dataset, tmp_path / "vision", progress=False)
    tactile = TinyAgent(checkpoint=out / "model.pt")
    vision = TinyVisionAgent(checkpoint=tmp_path / "vision" / "model.pt")
    overrides = {"max_episode_steps": 6, "obs_mode": "rgb_tactile", "image_size": 32}
    for protocol, target in (
        ("transfer-sensor", "gelsight_mini"),
        ("transfer-embodiment", "tacumi"),
    ):
        wl = build_work_list(protocol, tasks="probe", settings=target, overrides=overrides)
        item = wl.items[0]
        field = protocol.removeprefix("transfer-")
        assert item.transfer == (field,) and item.env_kwargs[field] == target
        env = gym.make(item.env_id, **item.env_kwargs)
        for agent in (tactile, vision):  # outside a transfer protocol the mismatch is refused
            with pytest.raises(
                CheckpointMismatchError, match=f"{field} '.*' \\(requested '{target}'"
            ):
                agent.reset(episode_spec(env), 0)
        assert run_episode(env, vision, item)["steps"] == 6  # vision reads no lattice
        if field == "sensor":  # a tactile model would be fed gelsight_mini's lattice: refused
            with pytest.raises(CheckpointMismatchError, match="xense's 35x20 marker lattice"):
                run_episode(env, tactile, item)
        else:  # the same sensor on another embodiment: transfer is what is measured
            assert run_episode(env, tactile, item)["steps"] == 6
        env.close()


def test_a_truncated_or_foreign_checkpoint_names_the_file(trained, tmp_path):
    out, _ = trained
    bad = tmp_path / "model.pt"
    data = (out / "model.pt").read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    (tmp_path / "model.pt.sha256").write_bytes((out / "model.pt.sha256").read_bytes())
    with pytest.raises(CheckpointError, match=f"{bad}.*truncated"):
        TinyAgent(checkpoint=bad)
    with pytest.raises(CheckpointError, match="not a model checkpoint"):
        TinyAgent(checkpoint=out / STATE_NAME)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        TinyAgent(checkpoint=tmp_path / "missing.pt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no \*\.pt checkpoints"):
        TinyAgent(checkpoint=tmp_path / "empty")


def test_tactile_reaches_the_action_only_when_configured():
    """DP+tactile's claim: the tactile window changes the planned chunk; DP's ignores it."""
    shapes = ObservationShapes(image_size=32)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    batch = {
        "rgb_wrist": torch.rand(1, 2, 3, 32, 32),
        "tactile_left": torch.from_numpy(rng.normal(size=(1, 8, 35, 20, 3)).astype(np.float32)),
        "tactile_right": torch.from_numpy(rng.normal(size=(1, 8, 35, 20, 3)).astype(np.float32)),
        "proprio": torch.rand(1, 2, 10),
    }
    pressed = {**batch, "tactile_left": batch["tactile_left"] + 3.0}
    frames = {k: rng.normal(size=(64, 35, 20, 3)) for k in ("tactile_left", "tactile_right")}
    vision_only = dataclasses.replace(TINY, observation=ObservationConfig())
    for config, sees_touch in ((TINY, True), (vision_only, False)):
        policy = DiffusionPolicy(config, shapes).eval()
        policy.fit(frames)
        a = policy.sample(batch, torch.Generator().manual_seed(1))
        b = policy.sample(pressed, torch.Generator().manual_seed(1))
        assert (not torch.equal(a, b)) == sees_touch


def test_the_inference_sweep_repeats_the_trainers_held_out_error(trained, probe_dataset):
    out, summary = trained
    rows = TinyAgent.sweep_inference_steps(probe_dataset, out / "model.pt", [2, 10], repeats=2)
    assert [r["steps"] for r in rows] == [2, 10]
    assert np.allclose(rows[1]["rmse"], summary["eval"]["rmse"], atol=1e-5)
    assert all(r["plan_ms"] > 0 for r in rows)


def test_an_installed_model_is_run_by_default_and_costed_by_the_bench(trained, tmp_path):
    from vtbench import bench
    from vtbench.agents.registry import make_agent, register_agent, unregister_agent

    out, _ = trained

    class Installed(TinyAgent):
        name = "tiny_installed"
        checkpoint_dir = tmp_path / "checkpoints"

    dest = Installed.install(out / "model.pt", "probe")
    assert dest == tmp_path / "checkpoints" / "probe.pt"
    register_agent("tiny_installed", Installed)
    try:
        agent = make_agent("tiny_installed")
        assert agent.default_checkpoint == Installed.checkpoint_dir
        assert agent.training_provenance()["probe"]["file"] == "probe.pt"
        assert "tiny_installed" in bench.trained_agents()
        row = bench.agent_costs("tiny_installed", plans=2)["probe"]
        assert row["parameters"] > 0 and row["plan_ms"] > 0 and row["control_step_ms"] > 0
        assert row["train_steps"] == 20
    finally:
        unregister_agent("tiny_installed")


def test_train_without_a_dataset_says_how_to_build_it(tmp_path, capsys):
    from vtbench.cli import main

    code = main(["train", "--agent", "dp", "--task", "grasp", "--data", str(tmp_path / "none")])
    assert code == 2
    assert "vtbench data build --families grasp" in capsys.readouterr().err


def test_config_overrides_are_applied_and_unknown_fields_named():
    from vtbench.learning.config import with_overrides

    over = {"train.optim.lr": 3e-4, "policy.image.blocks": [1, 1, 1], "other.x": 1}
    train = with_overrides(TinyAgent.train_config, "train", over)
    assert train.optim.lr == 3e-4 and train.steps == TinyAgent.train_config.steps
    assert with_overrides(TINY, "policy", over).image.blocks == (1, 1, 1)
    with pytest.raises(ValueError, match="no field 'lrr'"):
        with_overrides(TinyAgent.train_config, "train", {"train.optim.lrr": 1.0})


def tactile_batch(rng):
    return {
        "rgb_wrist": torch.rand(2, 2, 3, 32, 32),
        "tactile_left": torch.from_numpy(rng.normal(size=(2, 8, 35, 20, 3)).astype(np.float32)),
        "tactile_right": torch.from_numpy(rng.normal(size=(2, 8, 35, 20, 3)).astype(np.float32)),
        "proprio": torch.rand(2, 2, 10),
    }


def fitted_policy(config, rng):
    torch.manual_seed(0)
    policy = DiffusionPolicy(config, ObservationShapes(image_size=32))
    policy.fit({k: rng.normal(size=(64, 35, 20, 3)) for k in ("tactile_left", "tactile_right")})
    return policy


def test_tactile_held_at_its_training_mean_cuts_touch_from_the_plan():
    """The diagnostic: held, a pressed pad no longer changes the chunk; observed, it does."""
    rng = np.random.default_rng(0)
    policy = fitted_policy(TINY, rng).eval()
    batch = tactile_batch(rng)
    pressed = {**batch, "tactile_left": batch["tactile_left"] + 3.0}

    def plans():
        return [policy.sample(b, torch.Generator().manual_seed(1)) for b in (batch, pressed)]

    a, b = plans()
    assert not torch.equal(a, b)
    policy.encoder.hold_tactile_at_mean()
    held, held_pressed = plans()
    assert torch.equal(held, held_pressed) and not torch.equal(held, a)
    conv = dataclasses.replace(
        TINY, observation=dataclasses.replace(TINY.observation, tactile_encoder="conv")
    )
    with pytest.raises(ValueError, match="needs PCA encoders"):
        fitted_policy(conv, rng).encoder.hold_tactile_at_mean()


def test_tactile_dropout_replaces_whole_windows_by_the_mean_in_training_only():
    rng = np.random.default_rng(0)
    batch = tactile_batch(rng)
    obs = TINY.observation
    dropped = fitted_policy(
        dataclasses.replace(TINY, observation=dataclasses.replace(obs, tactile_dropout=1.0)), rng
    )
    enc = dropped.encoder
    in_training = enc.train()._tactile_features(batch, torch.Generator().manual_seed(0))
    at_run_time = enc.eval()._tactile_features(batch, None)
    enc.hold_tactile_at_mean()
    held = enc._tactile_features(batch, None)
    assert torch.equal(in_training, held) and not torch.equal(held, at_run_time)
    half = dataclasses.replace(TINY, observation=dataclasses.replace(obs, tactile_dropout=0.5))
    enc = fitted_policy(half, rng).encoder.train()
    seen = {
        bool((enc._tactile_features(batch, torch.Generator().manual_seed(s))[0] == 0).all())
        for s in range(20)
    }
    assert seen == {True, False}  # some windows dropped, some kept


def test_a_tactile_bottleneck_narrows_the_window_and_still_carries_touch():
    rng = np.random.default_rng(0)
    narrow = dataclasses.replace(
        TINY, observation=dataclasses.replace(TINY.observation, tactile_bottleneck=8)
    )
    wide, thin = fitted_policy(TINY, rng).eval(), fitted_policy(narrow, rng).eval()
    assert wide.encoder.out_dim - thin.encoder.out_dim == 8 * 2 * 4 - 8  # 8 frames x 2 pads x 4
    batch = tactile_batch(rng)
    pressed = {**batch, "tactile_left": batch["tactile_left"] + 3.0}
    a = thin.sample(batch, torch.Generator().manual_seed(1))
    assert not torch.equal(a, thin.sample(pressed, torch.Generator().manual_seed(1)))


def test_a_relative_gripper_model_adds_its_offset_to_the_width_measured_at_the_plan(
    probe_dataset, tmp_path, monkeypatch
):
    """The same sampled chunk gives width commands that move with the measured finger width
    (by exactly twice the width change, in action units) when the model learned relative
    commands, and commands that do not when it learned absolute ones."""
    out = tmp_path / "relative"
    train(probe_dataset, out, overrides={"policy.observation.relative_gripper": True})
    relative = TinyAgent(checkpoint=out / "model.pt")
    assert relative.active is None and relative.models["probe"].normalizer.relative_gripper
    env = make_env()
    commands = {}
    for name, agent in (("relative", relative), ("absolute", None)):
        agent = agent or TinyAgent(checkpoint=trained_absolute(probe_dataset, tmp_path))
        obs, _ = env.reset(seed=0)
        agent.reset(episode_spec(env), 0)
        m = agent.active
        monkeypatch.setattr(m.policy, "sample", lambda *a, **k: torch.zeros(1, 6, 7))
        history = ObservationHistory(visual_stride=4)
        history.push({k: obs[k] for k in m.config.observation.keys})
        window = history.window()
        plans = []
        for width in (0.3, 0.5):
            window["proprio"] = window["proprio"].copy()
            window["proprio"][-1, 9] = width
            plans.append(agent.plan(window)[:, 6])
        commands[name] = plans[1] - plans[0]
    np.testing.assert_allclose(commands["relative"], 0.4, atol=1e-5)
    np.testing.assert_allclose(commands["absolute"], 0.0, atol=1e-6)
    env.close()


def trained_absolute(data, tmp_path):
    out = tmp_path / "absolute"
    train(data, out)
    return out / "model.pt"


def test_family_settings_are_the_recipe_of_their_family_and_a_set_wins(probe_dataset):
    class PerFamily(TinyAgent):
        family_settings: ClassVar = {
            "probe": {"train.batch_size": 4, "policy.image.blocks": [1, 1, 1]}
        }

    run = PerFamily.prepare_training("probe", probe_dataset)
    assert run.train.batch_size == 4 and run.policy.image.blocks == (1, 1, 1)
    run = PerFamily.prepare_training("probe", probe_dataset, overrides={"train.batch_size": 2})
    assert run.train.batch_size == 2 and run.policy.image.blocks == (1, 1, 1)
    assert TinyAgent.prepare_training("probe", probe_dataset).train.batch_size == 8
