"""The state-oracle policies (dp_state, dp_tactile_state): the object state a camera could measure
in place of the image, from the data to the runtime, on a tiny model."""

import dataclasses
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

from vtbench.agents.checkpoint import CheckpointMismatchError
from vtbench.agents.protocol import episode_spec
from vtbench.agents.runtime import ObservationHistory
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import get_task
from vtbench.data.episode_file import load_episode
from vtbench.data.torch_dataset import OBJECT_STATE_KEY, WindowDataset
from vtbench.learning.agent import DiffusionPolicyAgent
from vtbench.learning.config import ImageEncoderConfig, MLPConfig, PCAConfig, UNetConfig
from vtbench.learning.policy import (
    DiffusionPolicy,
    DiffusionPolicyConfig,
    ObservationConfig,
    ObservationShapes,
    window_to_batch,
)
from vtbench.learning.trainer import TrainConfig

TINY_STATE = DiffusionPolicyConfig(
    observation=ObservationConfig(
        visual_keys=(), tactile_keys=("tactile_left", "tactile_right"), object_state=True
    ),
    pca=PCAConfig(components=4),
    proprio=MLPConfig(hidden=(16,), out_dim=8),
    object_state=MLPConfig(hidden=(16,), out_dim=8),
    unet=UNetConfig(down_dims=(16, 32), step_embed_dim=16),
)


class TinyStateAgent(DiffusionPolicyAgent):
    name = "tiny_state"
    policy_config = TINY_STATE
    train_config = TrainConfig(
        steps=10, batch_size=8, checkpoint_every=10, eval_every=10, eval_windows=8
    )
    privileged_reference = True


@pytest.fixture(scope="module")
def state_data(probe_dataset, tmp_path_factory):
    """A copy of the probe set: asking for the privileged statistics rewrites norm_stats.json."""
    root = tmp_path_factory.mktemp("state") / "probe"
    shutil.copytree(probe_dataset, root)
    (root / "norm_stats.json").unlink(missing_ok=True)
    return root


@pytest.fixture(scope="module")
def trained_state(state_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_state_run")
    with pytest.warns(UserWarning, match="no held-out"):
        TinyStateAgent.train("probe", state_data, out, progress=False)
    return out / "model.pt"


def probe_columns():
    return get_task("probe").observable_columns()


def test_the_training_sample_holds_the_observable_fields_normalised_from_the_privileged_stream(
    state_data,
):
    cols = probe_columns()
    ds = WindowDataset(state_data, None, tactile_keys=(), state_columns=cols)
    i, t = ds.samples[5]
    raw = ds.episodes[i].streams["privileged"].at(ds.steps("proprio", t, ds.lengths[i]))
    lo = np.asarray(ds.stats["privileged"]["min"])[list(cols)]
    hi = np.asarray(ds.stats["privileged"]["max"])[list(cols)]
    span = np.where(hi - lo < 1e-8, 1.0, hi - lo)
    expect = np.where(hi - lo < 1e-8, 0.0, 2 * (raw[:, list(cols)] - lo) / span - 1)
    got = ds[5][OBJECT_STATE_KEY].numpy()
    assert got.shape == (2, len(cols))
    np.testing.assert_allclose(got, expect, atol=1e-6)


def test_a_runtime_window_becomes_exactly_the_training_sample_object_state_included(state_data):
    obs = TINY_STATE.observation
    cols = probe_columns()
    ds = WindowDataset(
        state_data, None, visual_keys=(), tactile_keys=obs.tactile_keys, state_columns=cols
    )
    ep = load_episode(ds.files[0], state=False)
    history = ObservationHistory(visual_stride=ds.camera_every)
    anchor = 3 * ds.camera_every
    for step in range(anchor + 1):
        history.push({k: ep.streams[k].at(step) for k in obs.keys})
    batch = window_to_batch(history.window(), obs, ds.normalizer, cols)
    sample = ds[next(i for i, s in enumerate(ds.samples) if s == (0, anchor))]
    for key in (*obs.tactile_keys, obs.proprio_key, OBJECT_STATE_KEY):
        assert torch.equal(batch[key][0], sample[key]), key


def test_the_object_state_reaches_the_action():
    """The rung's mechanism: moving the object changes the plan (the state is not ignored)."""
    cols = probe_columns()
    shapes = ObservationShapes(object_state_fields=("x",), object_state_columns=cols)
    config = dataclasses.replace(
        TINY_STATE, observation=dataclasses.replace(TINY_STATE.observation, tactile_keys=())
    )
    torch.manual_seed(0)
    policy = DiffusionPolicy(config, shapes).eval()
    batch = {"proprio": torch.rand(1, 2, 10), OBJECT_STATE_KEY: torch.rand(1, 2, len(cols))}
    moved = {**batch, OBJECT_STATE_KEY: batch[OBJECT_STATE_KEY] + 0.5}
    a = policy.sample(batch, torch.Generator().manual_seed(1))
    b = policy.sample(moved, torch.Generator().manual_seed(1))
    assert not torch.equal(a, b)
    with pytest.raises(ValueError, match="object_state_columns"):
        DiffusionPolicy(config, ObservationShapes())


def test_a_state_agent_asks_for_the_privileged_vector_and_no_camera(trained_state):
    agent = TinyStateAgent(checkpoint=trained_state)
    assert agent.env_kwargs == {"obs_mode": "tactile", "image_size": 32, "privileged": True}
    assert set(agent.features) == {"tactile_left", "tactile_right", "proprio", "privileged"}
    model = agent.models["probe"]
    assert model.shapes.object_state_fields == get_task("probe").observable_fields
    env = gym.make("VT-Probe-v0", **agent.env_kwargs)
    actions = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        agent.reset(episode_spec(env), 3)
        run = []
        for _ in range(8):
            a = agent.act(obs)
            run.append(a)
            obs, *_ = env.step(a)
        actions.append(np.stack(run))
    env.close()
    assert np.array_equal(actions[0], actions[1])


def test_a_checkpoint_reading_other_columns_than_the_layout_gives_is_refused(
    trained_state, monkeypatch
):
    task = get_task("probe")
    reordered = PrivilegedLayout.parse("half_height indenter_pos(3) indenter_quat(4)")
    monkeypatch.setattr(task, "privileged_layout", reordered)
    with pytest.raises(CheckpointMismatchError, match="retrain it on the current layout"):
        TinyStateAgent(checkpoint=trained_state)


def test_training_on_a_task_without_observable_fields_is_refused(state_data, monkeypatch, tmp_path):
    monkeypatch.setattr(get_task("probe"), "observable_fields", ())
    with pytest.raises(ValueError, match="declares no observable_fields"):
        TinyStateAgent.train("probe", state_data, tmp_path / "x", progress=False)


TINY_AUX = dataclasses.replace(
    TINY_STATE,
    observation=ObservationConfig(visual_keys=("rgb_wrist",), object_state_aux=1.0),
    image=ImageEncoderConfig(width=8, blocks=(1,), keypoints=4, out_dim=8, image_size=32),
)


class TinyAuxAgent(DiffusionPolicyAgent):
    name = "tiny_aux"
    policy_config = TINY_AUX
    train_config = TinyStateAgent.train_config


def test_the_object_state_auxiliary_loss_reaches_the_image_encoder():
    """The mechanism: the regression's gradient shapes the image features (and only there)."""
    cols = probe_columns()
    shapes = ObservationShapes(image_size=32, object_state_columns=cols)
    torch.manual_seed(0)
    policy = DiffusionPolicy(TINY_AUX, shapes)
    batch = {
        "rgb_wrist": torch.rand(4, 2, 3, 32, 32),
        "proprio": torch.rand(4, 2, 10),
        OBJECT_STATE_KEY: torch.rand(4, 2, len(cols)) * 2 - 1,
        "action": torch.rand(4, 6, 7) * 2 - 1,
    }
    losses = policy.loss(batch, torch.Generator().manual_seed(0))
    assert set(losses) == {"loss", "diffusion", "object_state"}
    torch.testing.assert_close(losses["loss"], losses["diffusion"] + losses["object_state"])
    losses["object_state"].backward()
    stem = policy.encoder.images["rgb_wrist"].stem[0].weight.grad
    assert stem is not None and stem.abs().sum() > 0
    assert all(p.grad is None for p in policy.unet.parameters())
    plain = DiffusionPolicy(
        dataclasses.replace(TINY_AUX, observation=ObservationConfig(visual_keys=("rgb_wrist",))),
        shapes,
    )
    assert isinstance(plain.loss(batch, torch.Generator().manual_seed(0)), torch.Tensor)
    with pytest.raises(ValueError, match="no camera"):
        no_camera = ObservationConfig(visual_keys=(), object_state_aux=1.0)
        DiffusionPolicy(dataclasses.replace(TINY_AUX, observation=no_camera), shapes)


def test_an_agent_trained_with_the_auxiliary_loss_acts_from_the_camera_alone(state_data, tmp_path):
    """The state is a training target only: the agent asks the env for no privileged vector."""
    with pytest.warns(UserWarning, match="no held-out"):
        summary = TinyAuxAgent.train("probe", state_data, tmp_path, progress=False)
    header, *rows = (tmp_path / "loss.csv").read_text().splitlines()
    assert header == "step,loss,diffusion,object_state" and len(rows) == 10
    assert set(summary["final_loss_terms"]) == {"diffusion", "object_state"}
    agent = TinyAuxAgent(checkpoint=tmp_path / "model.pt")
    assert "privileged" not in agent.features
    assert not agent.env_kwargs.get("privileged")
    model = agent.models["probe"]
    assert model.shapes.object_state_columns == probe_columns()
    env = gym.make("VT-Probe-v0", **agent.env_kwargs)
    obs, _ = env.reset(seed=3)
    agent.reset(episode_spec(env), 3)
    assert "privileged" not in obs
    assert env.action_space.contains(agent.act(obs))
    env.close()
