"""ForceMimic: point clouds built at run time as in training, the per-family force threshold,
and the hybrid switch (the planned motion along the force axis replaced by force tracking)."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from vtbench.baselines.forcemimic import ForceMimicAgent
from vtbench.baselines.forcemimic.configuration import POLICY

from vtbench.agents.protocol import episode_spec
from vtbench.data import episode_file
from vtbench.data.torch_dataset import WindowDataset
from vtbench.learning.config import MLPConfig, PointNetConfig, UNetConfig
from vtbench.learning.force import ActionForcePolicy
from vtbench.learning.trainer import TrainConfig
from vtbench.sim.pointcloud import PointCloudConfig

TINY = dataclasses.replace(
    POLICY,
    policy=dataclasses.replace(
        POLICY.policy,
        pointnet=PointNetConfig(channels=(16, 32), out_dim=16),
        cloud=dataclasses.replace(POLICY.policy.cloud, points=32),
        proprio=MLPConfig(hidden=(16,), out_dim=8),
        unet=UNetConfig(down_dims=(16, 32), step_embed_dim=16),
    ),
)


class TinyForceMimic(ForceMimicAgent):
    name = "tiny_forcemimic"
    policy_config = TINY
    train_config = TrainConfig(
        steps=6, batch_size=8, checkpoint_every=6, eval_every=6, eval_windows=8
    )
    checkpoint_dir = None


@pytest.fixture(scope="module")
def trained(probe_all_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("forcemimic_run")
    with pytest.warns(UserWarning, match="no held-out"):
        summary = TinyForceMimic.train("probe", probe_all_dataset, out, progress=False)
    return out, summary


def test_the_threshold_is_half_the_90th_percentile_of_contact_force(trained, probe_all_dataset):
    out, _ = trained
    agent = TinyForceMimic(checkpoint=out / "model.pt")
    threshold = next(iter(agent.models.values())).checkpoint.extra["force_threshold_n"]
    ds = WindowDataset(probe_all_dataset, "train", visual_keys=(), tactile_keys=(), normalize=False)
    if not ds.files:
        ds = WindowDataset(
            probe_all_dataset, None, visual_keys=(), tactile_keys=(), normalize=False
        )
    forces = np.concatenate(
        [episode_file.load_episode(p, state=False).streams["wrench"].data[:, :3] for p in ds.files]
    )
    magnitude = np.linalg.norm(forces.astype(np.float64), axis=1)
    assert threshold == pytest.approx(0.5 * np.percentile(magnitude[magnitude > 0.2], 90))
    assert agent.env_kwargs["obs_mode"] == "all" and agent.replan_every == 40


def test_the_runtime_cloud_is_the_training_samples_cloud(trained, probe_all_dataset):
    """Replaying an episode's actions, the cloud the agent builds from the live depth frame at a
    plan step equals the training window's cloud anchored there, bit for bit."""
    out, _ = trained
    agent = TinyForceMimic(checkpoint=out / "model.pt")
    kw = ActionForcePolicy.window_kwargs(TINY)
    ds = WindowDataset(probe_all_dataset, None, **kw)
    ep = ds.episodes[0]
    kwargs = {k: v for k, v in ep.attrs["spec_kwargs"].items() if k != "task"}
    env = gym.make("VT-Probe-v0", **kwargs)
    obs, _ = env.reset(seed=int(ep.attrs["seed"]))
    agent.reset(episode_spec(env), int(ep.attrs["seed"]))
    actions = ep.streams["action"].data
    for t in range(9):
        agent.history.push(obs)
        if t == 8:
            break
        obs, *_ = env.step(actions[t])
    env.close()
    runtime = agent.window_clouds(agent.history.window())
    index = ds.samples.index((0, 8))
    np.testing.assert_array_equal(runtime, ds[index]["point_cloud"].numpy())


def hybrid_agent(trained, forces):
    out, _ = trained
    agent = TinyForceMimic(checkpoint=out / "model.pt")
    agent.active = next(iter(agent.models.values()))
    agent.active.checkpoint.extra["force_threshold_n"] = 2.0
    plan = np.zeros((20, 10))
    plan[:, 7:] = forces
    agent.schedule(plan)
    return agent


def test_a_chunk_of_strong_predicted_force_switches_to_tracking_it_along_its_axis(trained):
    """The predicted force pushes back along TCP -z at 5 N (pressing a surface along the
    approach axis) for 6 of 20 steps (30% > 20%): hybrid on that axis. The planned motion along
    it is cancelled, the sideways motion kept, and pressing too little (2 N measured) moves the
    TCP along the approach axis; below the share, or with hybrid=False, nothing changes."""
    forces = np.zeros((20, 3))
    forces[:6, 2] = -5.0
    agent = hybrid_agent(trained, forces)
    np.testing.assert_allclose(agent.direction, [0, 0, -1.0])
    down = np.array([0, 0, 0, 1.0, 0, 0, 0, -1.0, 0, 1.0], np.float32)  # TCP z = world -z
    obs = {"wrench": np.array([0, 0, -2.0, 0, 0, 0], np.float32), "proprio": down}
    agent._since_plan = 0
    planned = np.array([0.3, 0.0, 0.5, 0, 0, 0, 0])
    residual = agent.correct(obs, planned)
    moved = (planned[:3] + residual[:3]) * agent.step_m  # world frame
    assert moved[0] == pytest.approx(0.3 * agent.step_m)  # sideways: as planned
    # Along the axis: 3 N short of the predicted 5 N -> 30 mm/s toward the surface (world -z).
    assert moved[2] == pytest.approx(-0.03 / 60, abs=1e-9)
    weak = forces.copy()
    weak[3:6] = 0.0  # 3 of 20 steps: 15%
    assert hybrid_agent(trained, weak).direction is None
    off = TinyForceMimic(checkpoint=trained[0] / "model.pt", hybrid=False)
    off.active = next(iter(off.models.values()))
    off.active.checkpoint.extra["force_threshold_n"] = 2.0
    off.schedule(np.concatenate([np.zeros((20, 7)), forces], 1))
    assert off.direction is None and not off.correct(obs, planned).any()


def test_the_agent_runs_an_episode_start(trained):
    out, _ = trained
    agent = TinyForceMimic(checkpoint=out / "model.pt")
    env = gym.make("VT-Probe-v0", **agent.env_kwargs)
    obs, _ = env.reset(seed=2)
    agent.reset(episode_spec(env), 2)
    for _ in range(3):
        obs, *_ = env.step(agent.act(obs))
    env.close()
    assert agent.plans == 1 and agent.planned_force.shape == (40, 3)


def test_a_cloud_config_is_saved_with_the_policy():
    assert isinstance(TINY.policy.cloud, PointCloudConfig) and TINY.policy.chunk == 20


def test_a_set_without_depth_frames_says_how_to_render_them(probe_dataset):
    kw = ActionForcePolicy.window_kwargs(TINY)
    with pytest.raises(ValueError, match=r"data replay .* --obs-mode all"):
        WindowDataset(probe_dataset, None, **{**kw, "force_key": None})
