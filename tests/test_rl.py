"""vtbench rl: a PPO smoke run through worker processes, its curve, and the sb3 agent adapter."""

from __future__ import annotations

import json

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


def test_a_smoke_run_writes_the_policy_its_sidecar_and_a_curve(trained):
    out, path = trained
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["algo"] == "PPO"
    assert meta["env_kwargs"] == {**rl.ENV_KWARGS, "max_episode_steps": 40}
    assert meta["steps"] >= 256 and meta["ppo"]["n_steps"] == 64
    curve = rl.read_curve(out / "seed0" / "curve.csv")
    assert len(curve) >= 4 and set(np.unique(curve[:, 2])) <= {0.0, 1.0}
    assert (np.diff(curve[:, 0]) >= 0).all()
    assert main(["rl", "plot", str(out)]) == 0 and (out / "learning_curve.png").stat().st_size > 0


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
