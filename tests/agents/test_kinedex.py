"""KineDex: the force label of the windows, the joint (action, force) policy, and the admittance
law that tracks the predicted force with the measured wrist wrench at execution."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from vtbench.baselines.kinedex import KineDexAgent

from tests.learning.test_policy_training import TINY as TINY_DP
from vtbench.agents.protocol import episode_spec
from vtbench.data import episode_file
from vtbench.data.torch_dataset import FORCE_KEY, WindowDataset
from vtbench.learning.force import ActionForceConfig
from vtbench.learning.policy import ObservationConfig
from vtbench.learning.trainer import TrainConfig

TINY = ActionForceConfig(policy=TINY_DP)  # the core tests' tiny DP+tactile


class TinyKineDex(KineDexAgent):
    name = "tiny_kinedex"
    policy_config = TINY
    train_config = TrainConfig(
        steps=8, batch_size=8, checkpoint_every=8, eval_every=8, eval_windows=8
    )
    checkpoint_dir = None


@pytest.fixture(scope="module")
def trained(probe_all_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("kinedex_run")
    with pytest.warns(UserWarning, match="no held-out"):
        TinyKineDex.train("probe", probe_all_dataset, out, progress=False)
    return out


def test_the_force_label_is_the_wrench_after_each_action_of_the_chunk(probe_all_dataset):
    ds = WindowDataset(probe_all_dataset, None, visual_keys=(), normalize=False, force_key="wrench")
    i, t = ds.samples[5]
    ep = episode_file.load_episode(ds.files[i], state=False)
    steps = np.minimum(t + 4 * np.arange(6) + 1, ep.n_steps)
    np.testing.assert_array_equal(ds[5][FORCE_KEY].numpy(), ep.streams["wrench"].data[steps])


def test_a_set_without_the_wrench_is_refused_with_how_to_collect_it(probe_dataset):
    with pytest.raises(ValueError, match="--obs-mode all"):
        WindowDataset(probe_dataset, None, visual_keys=(), force_key="wrench")


def test_the_policy_denoises_actions_and_forces_and_the_agent_asks_for_the_wrench(trained):
    agent = TinyKineDex(checkpoint=trained / "model.pt")
    assert agent.env_kwargs["wrench"] is True
    m = next(iter(agent.models.values()))
    assert m.policy.policy.config.action_dim == 10  # 7 action + 3 force dimensions
    env = gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=32, wrench=True)
    obs, _ = env.reset(seed=1)
    agent.reset(episode_spec(env), 1)
    action = agent.act(obs)
    env.close()
    assert action.shape == (7,) and agent.planned_force.shape == (4, 3)


def admittance_step(agent, measured_fz, predicted_fz):
    """One correct() call with a planned force and a measured wrench along TCP z."""
    agent.planned_force = np.tile([0.0, 0.0, predicted_fz], (4, 1))
    agent._since_plan = 0
    down = np.array([0, 0, 0, 1.0, 0, 0, 0, -1.0, 0, 1.0], np.float32)  # TCP z = world -z
    obs = {"wrench": np.array([0, 0, measured_fz, 0, 0, 0], np.float32), "proprio": down}
    return agent.correct(obs, np.zeros(7))


def test_pressing_less_than_predicted_moves_along_the_approach_axis_and_only_with_force_control(
    trained,
):
    """The mechanism KineDex claims: the predicted force is tracked. Measured Fz = -1 N against
    a predicted -3 N: the offset moves the TCP 4 mm further down (stiffness 500 N/m); holding
    the same error adds nothing more; the error's reversal backs off; without force control
    nothing moves."""
    agent = TinyKineDex(checkpoint=trained / "model.pt")
    first = admittance_step(agent, measured_fz=-1.0, predicted_fz=-3.0)
    np.testing.assert_allclose(first[:3] * agent.step_m, [0, 0, -0.004], atol=1e-9)
    assert not admittance_step(agent, -1.0, -3.0).any()  # an offset, not an integrator
    back = admittance_step(agent, -5.0, -3.0)
    np.testing.assert_allclose(back[:3] * agent.step_m, [0, 0, 0.008], atol=1e-9)
    far = admittance_step(agent, 20.0, -30.0)
    assert agent._offset[2] == pytest.approx(-agent.admittance.limit_m) and far[2] < 0
    off = TinyKineDex(checkpoint=trained / "model.pt", force_control=False)
    assert not admittance_step(off, -1.0, -3.0).any()


def test_the_joint_loss_reaches_the_force_dimensions(probe_all_dataset):
    """Changing only the force label changes the loss: force is a learned output."""
    from vtbench.learning.agent import tactile_fit_frames
    from vtbench.learning.force import ActionForcePolicy
    from vtbench.learning.policy import ObservationShapes
    from vtbench.learning.trainer import collate

    touch_only = ObservationConfig(visual_keys=(), tactile_keys=("tactile_left", "tactile_right"))
    config = dataclasses.replace(
        TINY, policy=dataclasses.replace(TINY.policy, observation=touch_only)
    )
    ds = WindowDataset(probe_all_dataset, None, **ActionForcePolicy.window_kwargs(config))
    torch.manual_seed(0)
    policy = ActionForcePolicy(config, ObservationShapes())
    policy.fit(tactile_fit_frames(ds, 0))
    batch = collate(ds, list(range(8)))
    loss = policy.loss(batch, torch.Generator().manual_seed(0))
    moved = {**batch, FORCE_KEY: batch[FORCE_KEY] + 1.0}
    assert not torch.allclose(loss, policy.loss(moved, torch.Generator().manual_seed(0)))
