"""vtbench rl: a PPO smoke run through worker processes, its curve, and the sb3 agent adapter."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from vtbench import rl
from vtbench.agents.registry import make_agent
from vtbench.cli import main
from vtbench.eval.protocols import build_work_list
from vtbench.eval.runner import evaluate


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("rl") / "VT-Probe-v0"
    small = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}
    short = {"max_episode_steps": 40}  # so that training episodes end within the smoke run
    path = rl.train("VT-Probe-v0", 0, 256, out / "seed0", 2, short, progress=False, ppo=small)
    return out, path


def test_a_smoke_run_writes_the_policy_its_sidecar_and_a_curve(trained, tmp_path, capsys):
    out, path = trained
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["algo"] == "PPO"
    assert meta["env_kwargs"] == {**rl.ENV_KWARGS, "max_episode_steps": 40}
    assert meta["steps"] >= 256 and meta["ppo"]["n_steps"] == 64
    curve = rl.read_curve(out / "seed0" / "curve.csv")
    assert len(curve) >= 4 and set(np.unique(curve[:, 2])) <= {0.0, 1.0}
    assert (np.diff(curve[:, 0]) >= 0).all()
    assert main(["rl", "plot", str(out)]) == 0 and (out / "learning_curve.png").stat().st_size > 0
    other, both = tmp_path / "other", tmp_path / "both.png"
    shutil.copytree(out, other)  # runs side by side (a before/after pair) need a file name
    assert main(["rl", "plot", str(out), str(other), "--out", str(both)]) == 0 and both.exists()
    assert main(["rl", "plot", str(out), str(other)]) == 2
    assert "--out PATH.png" in capsys.readouterr().err


def test_the_sb3_agent_runs_the_policy_through_the_protocols(trained, tmp_path):
    _, path = trained
    agent = make_agent("sb3", str(path))
    assert agent.env_kwargs == rl.ENV_KWARGS
    assert set(agent.features) == {"proprio", "privileged", "tactile_left", "tactile_right"}
    wl = build_work_list("ci", tasks="probe", overrides={"max_episode_steps": 20})
    run = evaluate(wl, "sb3", str(path), out_dir=tmp_path / "eval")
    assert run.complete and all(r["steps"] == 20 or r["terminated"] for r in run.records)
    again = evaluate(wl, "sb3", str(path), out_dir=tmp_path / "again")
    assert [r["return"] for r in run.records] == [r["return"] for r in again.records]


def test_the_sb3_agent_says_what_it_needs(trained, tmp_path):
    _, path = trained
    with pytest.raises(ValueError, match="needs --checkpoint"):
        make_agent("sb3")
    bare = tmp_path / "bare.zip"
    bare.write_bytes(path.read_bytes())
    with pytest.raises(ValueError, match="algo=PPO"):
        make_agent("sb3", str(bare))
    assert make_agent("sb3", str(bare), algo="PPO").env_kwargs == {}


def test_a_rerun_keeps_finished_seeds_and_settings_are_checked(trained, capsys):
    """``rl train`` resumes a cut-off run at its first unfinished seed; unknown PPO settings and
    malformed KEY=VALUE options are refused with the valid names."""
    out, path = trained
    meta = json.loads(path.with_suffix(".json").read_text())
    args = ["rl", "train", "--env", "VT-Probe-v0", "--seeds", "0", "--out", str(out)]
    assert main([*args, "--steps", str(meta["steps"]), "--no-progress"]) == 0
    assert "kept" in capsys.readouterr().out
    with pytest.raises(ValueError, match=r"unknown PPO settings.*log_std_init"):
        rl.train("VT-Probe-v0", 0, 64, out / "x", 1, progress=False, ppo={"lr": 1.0})
    assert main([*args, "--steps", "1", "--ppo", "n_steps"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main([*args, "--steps", "1", "--ppo", "lr=1"]) == 2
    assert "log_std_init" in capsys.readouterr().err


def test_term_weights_retrain_on_reweighted_terms_and_leave_the_env_alone():
    import gymnasium as gym

    env = gym.make("VT-Probe-v0", obs_mode="state", privileged=True)
    wrapped = rl.TermWeights(env, {"reach": 2.0, "failure": 0.0})
    wrapped.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(10):
        _, reward, _, _, info = wrapped.step(rng.uniform(-1, 1, 7).astype(np.float32))
        terms = info["reward_terms"]
        expected = sum(v * {"reach": 2.0, "failure": 0.0}.get(k, 1.0) for k, v in terms.items())
        assert reward == pytest.approx(expected)
        assert info["reward_terms"] is terms and "reach" in terms
    wrapped.close()


def test_expert_demonstrations_are_the_policy_view_of_expert_episodes():
    """Observations carry the PPO env's keys at every control step, the returns are the
    discounted returns-to-go of the training reward (reweighted terms included)."""
    kwargs = {**rl.ENV_KWARGS, "max_episode_steps": 30}
    demos = rl.expert_demonstrations("VT-Probe-v0", kwargs, 2, 0.9)
    n = len(demos.actions)
    assert n == 60 and demos.episodes == 2
    assert set(demos.obs) == {"proprio", "privileged", "tactile_left", "tactile_right"}
    assert all(len(v) == n for v in demos.obs.values())
    assert np.all(np.abs(demos.actions) <= 1.0)
    # G_t - gamma G_{t+1} is the step's reward: while the expert approaches, the reach term's
    rewards = demos.returns[:29] - 0.9 * demos.returns[1:30]
    assert np.all(np.abs(rewards) < 0.1) and rewards.sum() > 0.1
    unreached = rl.expert_demonstrations("VT-Probe-v0", kwargs, 2, 0.9, {"reach": 0.0})
    assert np.array_equal(unreached.actions, demos.actions)
    assert np.all(np.abs(unreached.returns) < 1e-6)


def test_behaviour_cloning_fits_the_expert_and_its_spread(tmp_path):
    """The cloned policy's deterministic action is closer to the expert's than PPO's initial one
    (the test fails if the fit is removed); its standard deviation is the fit's residual, or
    PPO's setting when that is asked for."""
    import torch

    kwargs = {**rl.ENV_KWARGS, "max_episode_steps": 30}
    demos = rl.expert_demonstrations("VT-Probe-v0", kwargs, 2, 0.99)
    settings = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "learning_rate": 0.0}
    scratch = rl.train(
        "VT-Probe-v0", 0, 64, tmp_path / "scratch", 1, kwargs, progress=False, ppo=settings
    )
    cloned = rl.train(
        "VT-Probe-v0",
        0,
        64,
        tmp_path / "cloned",
        1,
        kwargs,
        progress=False,
        ppo={**settings, "log_std_init": -1.5},
        bc={"episodes": 2, "epochs": 40, "fit_std": False},
    )
    fitted = rl.train(
        "VT-Probe-v0",
        0,
        64,
        tmp_path / "fitted",
        1,
        kwargs,
        progress=False,
        ppo=settings,
        bc={"episodes": 2, "epochs": 40, "min_std": 0.02},
    )
    from stable_baselines3 import PPO

    def action_error(path):
        model = PPO.load(str(path), device="cpu")
        obs = {k: v for k, v in demos.obs.items()}
        actions, _ = model.predict(obs, deterministic=True)
        return float(np.mean((actions - demos.actions) ** 2)), model

    before, _ = action_error(scratch)
    after, model = action_error(cloned)
    assert after < 0.25 * before
    assert torch.allclose(model.policy.log_std, torch.full((7,), -1.5))
    meta = json.loads(cloned.with_suffix(".json").read_text())["bc"]
    assert meta["episodes"] == 2 and meta["expert_steps"] == 60 and meta["action_mse"] < before
    _, model = action_error(fitted)
    extractor = model.policy.features_extractor  # standardised by the demonstrations' moments
    states = extractor.vector({k: torch.as_tensor(v) for k, v in demos.obs.items()})
    assert torch.allclose(extractor.vector_mean, states.mean(0), atol=1e-5)
    assert torch.allclose(extractor.vector_std, states.std(0).clamp_min(rl.MIN_VECTOR_STD))
    residual = json.loads(fitted.with_suffix(".json").read_text())["bc"]["residual_rms"]
    expected = np.log(np.maximum(residual, 0.02))
    assert np.allclose(model.policy.log_std.detach().numpy(), expected, atol=1e-6)
    assert min(residual) < 0.02 < max(residual)  # both branches of the floor
    with pytest.raises(ValueError, match=r"unknown behaviour-cloning settings.*episodes"):
        rl.train("VT-Probe-v0", 0, 64, tmp_path / "x", 1, progress=False, bc={"demos": 2})


def test_running_state_statistics_merge_rollouts_and_apply_at_the_next_one():
    """The extractor's standardisation after two rollouts is the mean and spread of both
    together (spread floored), applied only when the next rollout starts."""
    from types import SimpleNamespace

    import torch

    rng = np.random.default_rng(0)
    extractor = SimpleNamespace(
        vector_keys=["proprio", "privileged"],
        vector_mean=torch.zeros(3),
        vector_std=torch.ones(3),
    )
    buffer = SimpleNamespace()
    callback = rl.RunningVectorStats()
    callback.model = SimpleNamespace(
        rollout_buffer=buffer, policy=SimpleNamespace(features_extractor=extractor)
    )
    rollouts = []
    for scale in (1.0, 3.0):
        proprio = rng.normal(2.0, scale, (16, 2, 2))  # (steps, envs, dims)
        privileged = np.full((16, 2, 1), 0.5) + rng.normal(0, 1e-4, (16, 2, 1))
        buffer.observations = {"proprio": proprio, "privileged": privileged}
        callback.on_rollout_end()
        rollouts.append(np.concatenate([proprio, privileged], 2).reshape(-1, 3))
        assert torch.equal(extractor.vector_std, torch.ones(3))  # not applied yet
    callback.on_rollout_start()
    both = np.concatenate(rollouts)
    assert np.allclose(extractor.vector_mean.numpy(), both.mean(0), atol=1e-6)
    expected = np.maximum(both.std(0, ddof=1), rl.MIN_VECTOR_STD)
    assert np.allclose(extractor.vector_std.numpy(), expected, atol=1e-6)
    assert extractor.vector_std[2] == pytest.approx(rl.MIN_VECTOR_STD)


def test_a_run_continues_from_its_last_save_and_refuses_other_settings(tmp_path):
    """Asking a saved run for more steps continues the same policy (its counter, its curve,
    its state standardisation); a cut-off run resumes from the last periodic save, its curve
    trimmed to it; other settings are refused, naming what differs."""
    import torch
    from stable_baselines3 import PPO

    kwargs = {"max_episode_steps": 30}
    small = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}
    out = tmp_path / "seed0"
    path = rl.train("VT-Probe-v0", 0, 128, out, 1, kwargs, progress=False, ppo=small)
    first = json.loads(path.with_suffix(".json").read_text())
    assert first["steps"] == 128 and first["state_stats"]["count"] == 128
    before = PPO.load(str(path), device="cpu").policy.state_dict()
    rl.train("VT-Probe-v0", 0, 256, out, 1, kwargs, progress=False, ppo=small)
    second = json.loads(path.with_suffix(".json").read_text())
    assert second["steps"] == 256 and second["state_stats"]["count"] == 256
    assert second["train_seconds"] > first["train_seconds"]
    after = PPO.load(str(path), device="cpu").policy.state_dict()
    assert not torch.equal(before["action_net.weight"], after["action_net.weight"])
    curve = rl.read_curve(out / "curve.csv")
    assert (np.diff(curve[:, 0]) >= 0).all() and curve[-1, 0] > 128
    # a save at 128 steps, then "cut off": the curve holds later rows the resumed run retrains
    rows = np.vstack([curve[curve[:, 0] <= 128], [[200.0, 1.0, 0.0]]])
    rl._write_curve(out / "curve.csv", rows)
    meta = {**second, "steps": 128}
    path.with_suffix(".json").write_text(json.dumps(meta))
    rl.train("VT-Probe-v0", 0, 192, out, 1, kwargs, progress=False, ppo=small, save_every=64)
    resumed = rl.read_curve(out / "curve.csv")
    assert [200.0, 1.0, 0.0] not in resumed.tolist() and (np.diff(resumed[:, 0]) >= 0).all()
    with pytest.raises(ValueError, match=r"other ppo .*choose another --out"):
        rl.train("VT-Probe-v0", 0, 512, out, 1, kwargs, progress=False, ppo={"n_steps": 128})


def test_a_position_and_gripper_policy_commands_four_entries_and_never_rotates(tmp_path):
    """``actions="position_gripper"`` trains a 4-D policy (translation, gripper); the env and
    the ``sb3`` agent both get 7-D actions with the rotation entries 0, the gripper at index 6
    (``open_gripper`` starts it open there)."""
    import gymnasium as gym

    kwargs = {**rl.ENV_KWARGS, "max_episode_steps": 20}
    small = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "open_gripper": True}
    path = rl.train(
        "VT-Probe-v0", 0, 32, tmp_path, 1, kwargs, progress=False, ppo=small,
        actions="position_gripper",
    )  # fmt: skip
    assert json.loads(path.with_suffix(".json").read_text())["actions"] == "position_gripper"
    agent = make_agent("sb3", str(path))
    assert agent.model.action_space.shape == (4,)
    env = gym.make("VT-Probe-v0", **kwargs)
    obs, _ = env.reset(seed=0)
    action = agent.act(obs)
    assert action.shape == (7,) and np.all(action[3:6] == 0.0) and action[6] > 0.5
    wrapped = rl.ActionSubset(env, "position_gripper")
    assert wrapped.action(np.array([0.1, 0.2, 0.3, -1.0])).tolist() == pytest.approx(
        [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, -1.0]
    )
    env.close()
    with pytest.raises(ValueError, match="unknown action set 'xyz'; valid: full"):
        rl.action_dims("xyz")


def test_the_expert_anchor_pulls_a_drifted_policy_back_at_a_decaying_rate(tmp_path):
    """After PPO has moved a cloned policy away from the expert, the anchor's steps bring its
    actions on the demonstrations back (the test fails if the anchor's fit is removed); its
    learning rate decays per rollout and the run records the anchor's settings."""
    import torch
    from stable_baselines3 import PPO

    kwargs = {**rl.ENV_KWARGS, "max_episode_steps": 30}
    demos = rl.expert_demonstrations("VT-Probe-v0", kwargs, 2, 0.99)
    settings = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}
    bc = {"episodes": 2, "epochs": 40, "anchor_steps": 2, "anchor_decay": 0.5}
    path = rl.train("VT-Probe-v0", 0, 128, tmp_path, 1, kwargs, False, settings, bc=bc)
    assert json.loads(path.with_suffix(".json").read_text())["bc"]["anchor_steps"] == 2
    model = PPO.load(str(path), device="cpu")

    def action_error():
        actions, _ = model.predict(demos.obs, deterministic=True)
        return float(np.mean((actions - demos.actions) ** 2))

    cloned = action_error()
    with torch.no_grad():  # what a bad PPO update does to the cloned actor
        model.policy.action_net.bias.add_(0.5)
    drifted = action_error()
    anchor = rl.ExpertAnchor(demos, 60, 1e-3, 0.5, 64, 0)
    anchor.init_callback(model)
    assert anchor.rate() == pytest.approx(1e-3 * 0.5**2)  # 128 steps: two rollouts of 64
    model.num_timesteps = 0
    anchor.on_rollout_start()
    assert drifted > 0.2 and action_error() < 0.5 * drifted and cloned < drifted
    with pytest.raises(ValueError, match="needs demonstrations: set episodes"):
        rl.train("VT-Probe-v0", 0, 64, tmp_path / "x", 1, kwargs, False, bc={"anchor_steps": 1})


def test_training_objects_go_to_the_workers_and_demonstrations_in_turn(monkeypatch, tmp_path):
    """``objects="train"``: the task's training objects, one env kwarg each, cycled over the
    demonstration episodes; fewer workers than objects is refused, naming how many it needs."""
    import gymnasium as gym

    assert rl.training_objects("VT-Probe-v0") == [
        {"indenter": "box"},
        {"indenter": "cylinder"},
        {"indenter": "sphere"},
    ]
    made = []
    make = gym.make
    monkeypatch.setattr(rl.gym, "make", lambda env_id, **kw: made.append(kw) or make(env_id, **kw))
    kwargs = {**rl.ENV_KWARGS, "max_episode_steps": 5}
    variants = rl.training_objects("VT-Probe-v0")[1:]
    demos = rl.expert_demonstrations("VT-Probe-v0", kwargs, 3, 0.99, variants=variants)
    assert [kw["indenter"] for kw in made] == ["cylinder", "sphere"] and demos.episodes == 3
    with pytest.raises(
        ValueError, match=r"a worker per training object \(3 for VT-Probe-v0, got 2"
    ):
        rl.train("VT-Probe-v0", 0, 64, tmp_path, 2, progress=False, objects="train")


def test_a_committed_probe_policy_still_lifts_the_block(tmp_path):
    """The PPO policy in ``docs/rl`` (seed 1, 200k steps; 17 of 20 on this protocol) lifts the
    box in the protocol's first episodes through the ``sb3`` agent: a regression check of the
    adapter, the action expansion and the policy's state standardisation together."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    policy = root / "docs" / "rl" / "VT-Probe-v0" / "seed1" / "model.zip"
    wl = build_work_list(str(root / "docs" / "protocols" / "rl-default-object.json"), "probe")
    run = evaluate(wl, "sb3", str(policy), out_dir=tmp_path, limit=4)
    assert len(run.records) == 4 and sum(r["success"] for r in run.records) >= 3
