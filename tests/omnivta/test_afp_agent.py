"""The AFP's touch inputs (TactileVAE latents, the predictor's future latents, the contact label)
are the same for a training window and for the agent at run time, and the agent trains, loads and
plans through them."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from vtbench.omnivta.policy import OmniVTAAgent, OmniVTANoRLTCAgent
from vtbench.omnivta.policy.configuration import (
    ZERO_TARGETS,
    AFPConfig,
    FusionConfig,
    LTDConfig,
    TouchConfig,
)
from vtbench.omnivta.policy.reflex import past_deltas
from vtbench.omnivta.policy.touch import (
    CONDITION_STEPS,
    CONTACT,
    CURRENT_LATENT,
    PREDICTED_LATENTS,
    TOUCH_STREAMS,
    WINDOW_FRAMES,
    AFPWindows,
    TouchModels,
    TouchState,
    episode_touch,
)

from tests.learning.test_policy_training import TINY
from vtbench.agents.checkpoint import CheckpointError, CheckpointMismatchError
from vtbench.agents.protocol import episode_spec
from vtbench.agents.runtime import ObservationHistory
from vtbench.data import episode_file
from vtbench.data.torch_dataset import WindowDataset
from vtbench.learning.policy import ObservationConfig
from vtbench.learning.trainer import TrainConfig

F16_ULP = 4e-3  # one float16 step at the latents' largest values (|z| < 8)

TINY_AFP = AFPConfig(
    policy=dataclasses.replace(
        TINY,
        observation=ObservationConfig(tactile_keys=()),
        image=dataclasses.replace(TINY.image, image_size=96),
    ),
    ltd=LTDConfig(width=8),
    fusion=FusionConfig(contact_hidden=8, gate_hidden=8),
)


class TinyAFPAgent(OmniVTANoRLTCAgent):
    name = "tiny_afp"
    policy_config = TINY_AFP
    train_config = TrainConfig(
        steps=4, batch_size=4, checkpoint_every=4, eval_every=4, eval_windows=4
    )
    checkpoint_dir = None


@pytest.fixture(scope="module", autouse=True)
def touch_cache(tmp_path_factory):
    """The touch cache of these tests' sets under a temporary folder, not the repo's runs/."""
    from vtbench.omnivta.policy import touch

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(touch, "CACHE_DIR", tmp_path_factory.mktemp("afp_cache"))
        yield


@pytest.fixture(scope="module")
def probe96(tmp_path_factory):
    """Two probe episodes at the world model's 96 px camera (its visual latents are 6 x 6), one
    of them perturbed (recovery labels for the RLTC)."""
    from tests.conftest import PROBE
    from vtbench.data.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("probe96")
    settings = {**PROBE, "episodes": 2, "recovery_fraction": 0.5, "image_size": 96}
    collect(CollectConfig(out=str(root), **settings))
    return root


@pytest.fixture(scope="module")
def models():
    return TouchModels()


def replay_touch(ep, state: TouchState, last_step: int):
    """The touch the agent computes at every plan (every 4 steps) of a recorded episode."""
    history = ObservationHistory(
        visual_frames=2,
        tactile_frames=WINDOW_FRAMES,
        proprio_samples=CONDITION_STEPS,
        visual_stride=4,
        proprio_stride=1,
    )
    state.reset(int(ep.attrs["seed"]), str(ep.attrs["embodiment"]))
    out = []
    for t in range(last_step + 1):
        step = np.array([t])
        history.push({k: ep.streams[k].at(step)[0] for k in TOUCH_STREAMS[:-1]})
        if t % 4 == 0:
            out.append(state(history.window(), t))
    return out


def test_run_time_touch_equals_the_training_windows(probe96, models):
    """The agent's plan-time latents (one encoder pass of the newest 20 frames, the previous
    latent reused) and prediction equal the training pass over the whole episode, to float16
    rounding, and the contact label is the recorded interaction contact ahead of the plan."""
    file = sorted(probe96.rglob("*.h5"))[0]
    ep = episode_file.load_episode(file, TOUCH_STREAMS, state=False)
    anchors = np.arange(0, ep.n_steps, 4)
    training = episode_touch(ep, models, anchors)
    assert training[PREDICTED_LATENTS].shape[1:3] == (6, 2)
    run_time = replay_touch(ep, TouchState(models), int(anchors[-1]))
    for key in (CURRENT_LATENT, PREDICTED_LATENTS):
        got = np.stack([r[key] for r in run_time]).astype(np.float32)
        np.testing.assert_allclose(got, training[key].astype(np.float32), atol=F16_ULP, rtol=0)
        assert np.abs(got).max() > 0.1  # not a zero tensor on both sides
    contact = ep.streams["contact"].data.astype(bool)
    expected = [contact[t + 1 : min(t + 25, ep.n_steps) + 1].any() for t in anchors]
    np.testing.assert_array_equal(training[CONTACT], expected)
    assert 0 < training[CONTACT].mean() < 1


def test_a_prediction_does_not_depend_on_the_batch_it_is_in(probe96):
    """The diffusion predictor's noise is seeded per plan (episode seed, step): a window's
    prediction in a batch of training windows is the one the agent draws alone."""
    vtwm = TouchModels(TouchConfig(predictor="world_model", ddim_steps=2))
    file = sorted(probe96.rglob("*.h5"))[0]
    ep = episode_file.load_episode(file, TOUCH_STREAMS, state=False)
    both = episode_touch(ep, vtwm, np.array([40, 80]))
    alone = episode_touch(ep, vtwm, np.array([80]))
    np.testing.assert_allclose(
        both[PREDICTED_LATENTS][1].astype(np.float32),
        alone[PREDICTED_LATENTS][0].astype(np.float32),
        atol=F16_ULP,
        rtol=0,
    )
    assert not np.allclose(both[PREDICTED_LATENTS][0], both[PREDICTED_LATENTS][1], atol=0.05)


def test_the_training_windows_carry_each_samples_touch(probe96, models):
    base = WindowDataset(probe96, None, tactile_keys=())
    windows = AFPWindows(base, models)
    i, t = base.samples[7]
    ep = episode_file.load_episode(base.files[i], TOUCH_STREAMS, state=False)
    alone = episode_touch(ep, models, np.array([t]))
    sample = windows[7]
    assert set(sample) >= {"rgb_wrist", "proprio", "action", CURRENT_LATENT, CONTACT}
    np.testing.assert_allclose(
        sample[PREDICTED_LATENTS].numpy(),
        alone[PREDICTED_LATENTS][0].astype(np.float32),
        atol=F16_ULP,
        rtol=0,
    )
    assert float(sample[CONTACT]) == float(alone[CONTACT][0])
    cached = AFPWindows(base, models)  # read back from the cache
    np.testing.assert_array_equal(cached.touch[CURRENT_LATENT], windows.touch[CURRENT_LATENT])


@pytest.fixture(scope="module")
def trained(probe96, tmp_path_factory):
    out = tmp_path_factory.mktemp("afp_run")
    with pytest.warns(UserWarning, match="no held-out"):
        TinyAFPAgent.train("probe", probe96, out, progress=False)
    return out


def test_the_agent_plans_from_touch_and_reports_its_gate(trained):
    agent = TinyAFPAgent(checkpoint=trained / "model.pt")
    assert {"tactile_left", "tactile_right", "rgb_wrist"} <= set(agent.features)
    env = gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=96)
    obs, _ = env.reset(seed=3)
    agent.reset(episode_spec(env), 3)
    for _ in range(9):
        action = agent.act(obs)
        obs, *_ = env.step(action)
    env.close()
    assert action.shape == (7,) and np.isfinite(action).all()
    assert agent.plans == 3
    assert 0.0 < agent.last_contact_probability < 1.0
    assert 0.0 < agent.last_tactile_weight < 1.0


def test_a_checkpoint_trained_on_other_touch_models_is_refused(trained, tmp_path):
    from vtbench.agents.checkpoint import load_model_checkpoint, save_model_checkpoint

    ckpt = load_model_checkpoint(trained / "model.pt")
    touch = {**ckpt.extra["touch_checkpoints"], "predictor": "0" * 64}
    path = tmp_path / "other.pt"
    save_model_checkpoint(
        path,
        ckpt.state_dict,
        configs=ckpt.configs,
        normalizer=ckpt.normalizer,
        context=ckpt.context,
        extra={**ckpt.extra, "touch_checkpoints": touch},
    )
    with pytest.raises(CheckpointMismatchError, match="retrain it"):
        TinyAFPAgent(checkpoint=path)


def test_the_held_at_mean_diagnostic_is_refused_with_why(trained):
    agent = TinyAFPAgent(checkpoint=trained / "model.pt")
    with pytest.raises(ValueError, match="tactile-feature policies"):
        next(iter(agent.models.values())).policy.encoder.hold_tactile_at_mean(True)


# -- the reflexive latent tactile controller ---------------------------------------------------
class TinyOmniVTA(OmniVTAAgent):
    name = "tiny_omnivta"
    policy_config = TINY_AFP
    train_config = TinyAFPAgent.train_config
    reflex_train_config = TrainConfig(
        steps=30, batch_size=16, checkpoint_every=30, eval_every=30, eval_windows=16
    )
    checkpoint_dir = None


@pytest.fixture(scope="module")
def trained_reflex(probe96, tmp_path_factory):
    out = tmp_path_factory.mktemp("omnivta_run")
    with pytest.warns(UserWarning, match="no held-out"):
        summary = TinyOmniVTA.train("probe", probe96, out, progress=False)
    return out, summary


def test_past_actions_are_tcp_frame_deltas_with_the_gripper_change():
    # A TCP whose x axis is world y and y axis world -x (a 90 degree yaw): world +y is TCP +x.
    proprio = np.zeros(10)
    proprio[3:6], proprio[6:9] = [0, 1, 0], [-1, 0, 0]
    actions = np.zeros((3, 7))
    actions[1, 1], actions[1, 6] = 0.5, 0.2
    actions[2, 6] = -0.4
    out = past_deltas(actions, proprio)
    np.testing.assert_allclose(out[0, :3], [0.5, 0, 0], atol=1e-7)
    np.testing.assert_allclose(out[:, 6], [0.2, -0.6], atol=1e-7)


def test_the_reflex_stage_trains_on_recovery_residuals_with_the_afp_frozen(trained_reflex):
    out, summary = trained_reflex
    assert (out / "afp" / "model.pt").exists()  # stage 1, resumable on its own
    from vtbench.agents.checkpoint import load_model_checkpoint

    ckpt = load_model_checkpoint(out / "model.pt")
    assert ckpt.extra["stage"] == "reflex" and ckpt.extra["recovery_samples"] > 0
    afp = load_model_checkpoint(out / "afp" / "model.pt")
    # The checkpoint's training time is both stages'.
    from vtbench.learning.agent import total_train_seconds

    total = ckpt.extra["train_seconds"] + afp.extra["train_seconds"]
    assert total_train_seconds(ckpt.extra) == pytest.approx(total, abs=0.11)
    for key, value in afp.state_dict.items():  # the slow policy is the stage-1 EMA, unchanged
        if not key.startswith("reflex."):
            torch.testing.assert_close(ckpt.state_dict[key], value)
    changed = [
        k
        for k in afp.state_dict
        if k.startswith("reflex.") and not torch.equal(afp.state_dict[k], ckpt.state_dict[k])
    ]
    assert changed
    assert set(summary["eval"]) >= {"rmse", "rms"}


def reflex_inputs(checkpoint, root):
    """(the trained model, its touch models, the AFP windows of ``root``, the slow actions)."""
    from vtbench.omnivta.policy import slow_actions

    agent = TinyOmniVTA(checkpoint=checkpoint)
    m = next(iter(agent.models.values()))
    models = agent.touch[m.config.touch].models
    windows = AFPWindows(WindowDataset(root, None, tactile_keys=()), models)
    return m, models, windows, slow_actions(windows, m.policy, None)


def test_the_recovery_target_is_the_expert_action_minus_the_slow_action(trained_reflex, probe96):
    from vtbench.omnivta.policy.reflex import RESIDUAL, RecoverySamples

    out, _ = trained_reflex
    m, models, windows, slow = reflex_inputs(out / "model.pt", probe96)
    samples = RecoverySamples(windows, models, m.config.reflex, slow, 0)
    k = next(j for j, (_, _, r) in enumerate(samples.rows) if r)
    i, t, _ = samples.rows[k]
    expert = windows.episodes[i].streams["action"].data[t]
    np.testing.assert_allclose(samples[k][RESIDUAL].numpy(), expert - slow([(i, t)])[0], atol=1e-5)
    normal = next(j for j, (_, _, r) in enumerate(samples.rows) if not r)
    assert not samples[normal][RESIDUAL].any()


def test_free_motion_gets_zero_targets_only_when_asked_for(trained_reflex, probe96):
    """The paper's rule (the default) draws zero-target samples from in-band contact only;
    ``in_band`` adds the free motion of the approach."""
    from vtbench.omnivta.policy.reflex import RecoverySamples

    from vtbench.data import episode_file

    out, _ = trained_reflex
    m, models, windows, slow = reflex_inputs(out / "model.pt", probe96)
    contact = [
        episode_file.load_episode(f, ("contact",), state=False).streams["contact"].data
        for f in windows.files
    ]

    def free_motion_samples(zero_targets):
        config = dataclasses.replace(m.config.reflex, zero_targets=zero_targets)
        rows = RecoverySamples(windows, models, config, slow, 0).rows
        return sum(not contact[i][t] for i, t, recovering in rows if not recovering)

    assert free_motion_samples("in_band") > 0
    assert free_motion_samples("contact") == 0
    with pytest.raises(ValueError, match="zero_targets"):
        dataclasses.replace(m.config.reflex, zero_targets="never")


def test_the_zero_target_rules_select_the_steps_their_names_say():
    from vtbench.omnivta.policy.reflex import zero_target_steps

    # steps: free motion, first-contact ramp (out of band), in-band contact, recovering
    recovery = np.array([False, False, False, True])
    out_of_band = np.array([False, True, False, True])
    contact = np.array([False, True, True, False])
    rules = {r: zero_target_steps(r, recovery, out_of_band, contact).tolist() for r in ZERO_TARGETS}
    assert rules == {
        "all": [True, True, True, False],
        "in_band": [True, False, True, False],
        "contact": [False, False, True, False],
    }


def test_the_reflex_answers_touch_within_one_control_step(trained_reflex):
    """A touch change at a step between two plans changes that step's action under the RLTC,
    and not with the residual scaled to zero (the AFP alone): the mechanism of the paper's
    60 Hz reflex, which an open-loop chunk cannot have."""
    out, _ = trained_reflex

    def actions(scale, poke):
        agent = TinyOmniVTA(checkpoint=out / "model.pt", scale=scale)
        env = gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=96)
        obs, _ = env.reset(seed=5)
        agent.reset(episode_spec(env), 5)
        got = []
        for step in range(6):
            if poke and step == 2:  # a non-plan step
                obs = {**obs, "tactile_left": obs["tactile_left"] + 0.5}
            got.append(agent.act(obs))
            obs, *_ = env.step(got[-1])
        env.close()
        return np.stack(got)

    base, poked = actions(None, False), actions(None, True)
    np.testing.assert_array_equal(base[:2], poked[:2])
    assert not np.allclose(base[2], poked[2])
    np.testing.assert_array_equal(actions(0.0, False)[2], actions(0.0, True)[2])


def test_omnivta_refuses_a_checkpoint_without_the_reflex(trained):
    with pytest.raises(CheckpointError, match="omnivta_no_rltc"):
        TinyOmniVTA(checkpoint=trained / "model.pt")


def test_the_gating_figure_traces_the_gate_at_every_plan(trained_reflex, tmp_path):
    from vtbench.omnivta.policy.figures import gating_traces, plot_gating, plot_reflex

    out, _ = trained_reflex
    agent = TinyOmniVTA(checkpoint=out / "model.pt")
    traces = gating_traces(agent, ["probe"])
    rows = traces["probe"]["rows"]
    weights = [r["last_tactile_weight"] for r in rows[1:]]
    assert all(0.0 < w < 1.0 for w in weights)
    assert len(rows) > 8
    plot_gating(traces, tmp_path / "gating.png")
    residual = [{**r, "last_residual": [0.1, 0, 0, 0, 0, 0, 0]} for r in rows]
    fake = {"omnivta": {"rows": residual, "perturbation_step": 5}}
    plot_reflex(fake, "probe", tmp_path / "reflex.png")
    assert (tmp_path / "gating.png").stat().st_size > 0 and (tmp_path / "reflex.png").exists()


def test_degraded_predictions_change_the_plan_and_zero_noise_is_the_agent(trained):
    def first_chunk(noise):
        agent = TinyAFPAgent(checkpoint=trained / "model.pt", prediction_noise=noise)
        env = gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=96)
        obs, _ = env.reset(seed=2)
        agent.reset(episode_spec(env), 2)
        agent.act(obs)
        env.close()
        return agent._slow

    np.testing.assert_array_equal(first_chunk(0.0), first_chunk(0.0))
    assert not np.allclose(first_chunk(0.0), first_chunk(2.0))
    with pytest.raises(ValueError, match="must be >= 0"):
        TinyAFPAgent(checkpoint=trained / "model.pt", prediction_noise=-1.0)


def test_a_transfer_to_another_lattice_is_refused_before_the_touch_models_meet_it(trained):
    """The TactileVAE's latent map is sized by the marker lattice the world model was trained
    on, so another sensor's fields are refused by name, not met by a shape error."""
    agent = TinyAFPAgent(checkpoint=trained / "model.pt")
    env = gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=96, sensor="tac3d")
    env.reset(seed=0)
    spec = episode_spec(env)
    spec = dataclasses.replace(spec, extra={**spec.extra, "transfer": ("sensor",)})
    env.close()
    with pytest.raises(CheckpointMismatchError, match="tac3d's 20x20 marker lattice"):
        agent.reset(spec, 0)
