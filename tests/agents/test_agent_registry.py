"""The agent registry: built-ins, errors that list names, entry points and in-tree folders."""

from __future__ import annotations

import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import vtbench.baselines
import vtbench.omnivta

import vtbench
from vtbench.agents import registry
from vtbench.agents.protocol import agent_env_kwargs, attach_env, episode_spec
from vtbench.core.errors import UnknownNameError

AGENT_SOURCE = textwrap.dedent('''
    import numpy as np

    class Zero:
        """always zero"""
        features = ()
        env_kwargs = {"obs_mode": "state"}

        def __init__(self, checkpoint=None, scale=0.0):
            self.checkpoint, self.scale = checkpoint, scale

        def reset(self, spec, seed):
            pass

        def act(self, obs):
            return np.full(7, self.scale, np.float32)

    def make(**kw):
        return Zero(**kw)
''')


@pytest.fixture
def clean_registry():
    yield
    for name in [
        m
        for m in sys.modules
        if m.startswith(("fake_vt_", "vtbench.baselines.fake", "vtbench.omnivta.fake"))
    ]:
        del sys.modules[name]
    registry.agent_entries(refresh=True)


def test_builtins_and_unknown_names_list_the_valid_ones():
    assert {"expert", "random"} <= set(registry.available_agents())
    with pytest.raises(UnknownNameError) as exc:
        registry.make_agent("no_such_agent")
    msg = str(exc.value)
    assert "unknown agent 'no_such_agent'" in msg and "expert" in msg and "random" in msg
    with pytest.raises(KeyError):  # UnknownNameError is a KeyError and a ValueError
        registry.make_agent("no_such_agent")


# Reserved names of learned agents that have not landed yet (an installed one leaves this list).
NOT_INSTALLED = sorted(set(registry.RESERVED) - set(registry.available_agents()))


@pytest.mark.parametrize("name", NOT_INSTALLED)
def test_reserved_names_say_they_are_not_installed_yet(name):
    with pytest.raises(UnknownNameError, match=r"not installed yet.*valid agents: .*expert"):
        registry.make_agent(name)


def test_entry_point_discovery(tmp_path, monkeypatch, clean_registry):
    (tmp_path / "fake_vt_agent.py").write_text(AGENT_SOURCE)
    dist = tmp_path / "fake_vt_agent-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-vt-agent\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vtbench.agents]\nfake_ep = fake_vt_agent:make\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "fake_ep" in registry.available_agents(refresh=True)
    entry = registry.agent_entries()["fake_ep"]
    assert "entry point fake_vt_agent:make" in entry.source
    agent = registry.make_agent("fake_ep", checkpoint="ckpt.pt", scale=0.25)
    assert agent.checkpoint == "ckpt.pt"
    assert agent.act({})[0] == pytest.approx(0.25)
    assert agent_env_kwargs(agent) == {"obs_mode": "state"}


def test_in_tree_discovery(tmp_path, monkeypatch, clean_registry):
    base_dir, omni_dir = tmp_path / "b", tmp_path / "o"
    pkg = base_dir / "fakebase"
    pkg.mkdir(parents=True)
    omni_dir.mkdir()
    (pkg / "__init__.py").write_text(AGENT_SOURCE + "\nAGENT = make\n")
    omni = omni_dir / "fakeomni.py"
    omni.write_text(AGENT_SOURCE + "\nAGENT = {'fakeomni': make, 'fakeomni_variant': make}\n")
    monkeypatch.setattr(vtbench.baselines, "__path__", [*vtbench.baselines.__path__, str(base_dir)])
    monkeypatch.setattr(vtbench.omnivta, "__path__", [*vtbench.omnivta.__path__, str(omni_dir)])
    names = registry.available_agents(refresh=True)
    assert {"fakebase", "fakeomni", "fakeomni_variant"} <= set(names)
    assert registry.agent_entries()["fakebase"].source == "vtbench.baselines.fakebase"
    assert registry.agent_entries()["fakeomni_variant"].source == "vtbench.omnivta.fakeomni"
    assert registry.make_agent("fakeomni_variant").act({}).shape == (7,)


def test_register_agent_and_protocol_check(clean_registry):
    class NotAnAgent:
        def act(self, obs):
            return np.zeros(7)

    registry.register_agent("half_agent", NotAnAgent)
    try:
        with pytest.raises(TypeError, match="missing: features, reset"):
            registry.make_agent("half_agent")
        with pytest.raises(ValueError, match="built-in"):
            registry.register_agent("expert", NotAnAgent)
    finally:
        registry.unregister_agent("half_agent")


def test_expert_wraps_the_task_expert_and_random_is_seeded():
    expert = registry.make_agent("expert")
    assert agent_env_kwargs(expert) == {"privileged": True, "obs_mode": "tactile"}
    env = gym.make("VT-Probe-v0", max_episode_steps=20, **agent_env_kwargs(expert))
    attach_env(expert, env)
    obs, _ = env.reset(seed=5)
    expert.reset(episode_spec(env), 5)
    a = expert.act(obs)
    assert a.shape == (7,) and np.all(np.abs(a) <= 1)
    # not attached: the expert is rebuilt from the episode spec
    other = registry.make_agent("expert")
    other.reset(episode_spec(env), 5)
    np.testing.assert_array_equal(other.act(obs), a)
    env.close()

    rnd = registry.make_agent("random")
    rnd.reset(episode_spec(env), 11)
    first = [rnd.act({}) for _ in range(3)]
    rnd.reset(episode_spec(env), 11)
    np.testing.assert_array_equal(first, [rnd.act({}) for _ in range(3)])
    assert all(x[6] == 1.0 for x in first)  # gripper open
    rnd2 = registry.make_agent("random", gripper="random")
    rnd2.reset(episode_spec(env), 11)
    assert rnd2.act({})[6] != 1.0
    with pytest.raises(ValueError, match="no checkpoint"):
        registry.make_agent("random", checkpoint="x.pt")


def test_checkpoint_hash(tmp_path):
    assert registry.checkpoint_hash(None) is None
    f = tmp_path / "a.pt"
    f.write_bytes(b"weights")
    h = registry.checkpoint_hash(f)
    assert h == registry.checkpoint_hash(str(f)) and len(h) == 64
    d = tmp_path / "dir"
    d.mkdir()
    (d / "w.bin").write_bytes(b"1")
    h1 = registry.checkpoint_hash(d)
    (d / "w.bin").write_bytes(b"2")
    assert registry.checkpoint_hash(d) != h1
    with pytest.raises(FileNotFoundError):
        registry.checkpoint_hash(tmp_path / "missing")


def test_vtbench_imported():
    assert "VT-Probe-v0" in vtbench.env_ids()
