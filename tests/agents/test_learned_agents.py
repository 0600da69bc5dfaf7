"""Checks every installed learned agent gets: its config, its committed checkpoints, its window.

Registry-driven: an agent folder whose ``AGENT`` is a
:class:`vtbench.learning.agent.DiffusionPolicyAgent` gets these checks without an edit here.
"""

import dataclasses

import pytest

from vtbench.agents.registry import available_agents, get_agent_factory
from vtbench.data.build import load_recipe
from vtbench.learning.agent import DiffusionPolicyAgent
from vtbench.learning.config import config_from_dict, config_to_dict, with_overrides

# All committed checkpoints of dp, dp_tactile, dp_state and dp_tactile_state together.
COMMITTED_LIMIT_MB = 40.0
LADDER = ("dp", "dp_tactile", "dp_state", "dp_tactile_state")
# Observation fields added to the learning core after checkpoints were committed, and the value
# those checkpoints were trained with (observations clipped, raw tactile features).
LEGACY_OBSERVATION = {"clip_observations": True, "tactile_bottleneck": 0}


def learned():
    out = {}
    for name in available_agents(refresh=True):
        try:
            factory = get_agent_factory(name)
        except ImportError:
            continue
        if isinstance(factory, type) and issubclass(factory, DiffusionPolicyAgent):
            out[name] = factory
    return out


LEARNED = learned()
OWN_WINDOWS = {"forcemimic": ((1, 1, 1), 80)}


def test_the_papers_diffusion_baselines_and_their_state_rungs_are_installed():
    assert set(LADDER) <= set(LEARNED)
    assert [LEARNED[n].privileged_reference for n in LADDER] == [False, False, True, True]


@pytest.mark.parametrize("name", sorted(LEARNED))
def test_config_round_trips_and_names_its_agent(name):
    cls = LEARNED[name]
    assert cls.name == name
    config = cls.policy_config
    assert config_from_dict(cls.policy_class.config_class, config_to_dict(config)) == config
    obs = config.observation
    # The paper's window (2 visual, 8 tactile frames, 2 proprio samples) and chunk (0.4 s, 6
    # actions at 15 Hz; RDP: 24 decoded at the control rate), or the method's own public
    # settings where its paper has them (ForceMimic: observation horizon 1, 20 actions).
    window, chunk = OWN_WINDOWS.get(name, ((2, 8, 2), 24))
    assert (obs.visual_frames, obs.tactile_frames, obs.proprio_samples) == window
    core = getattr(config, "policy", config)  # a policy wrapping the core's DiffusionPolicy
    control_steps = config.control_chunk if hasattr(config, "control_chunk") else 4 * core.chunk
    assert control_steps == chunk


COMMITTED = [
    (name, path)
    for name, cls in sorted(LEARNED.items())
    if cls.checkpoint_dir is not None
    for path in sorted(cls.checkpoint_dir.glob("*.pt"))
]


def test_the_diffusion_baselines_ship_checkpoints():
    assert {"dp", "dp_tactile"} <= {name for name, _ in COMMITTED}


@pytest.mark.parametrize(("name", "path"), COMMITTED, ids=[f"{n}-{p.stem}" for n, p in COMMITTED])
def test_committed_checkpoints_load_and_match_the_standard_recipe(name, path):
    cls = LEARNED[name]
    model = cls(checkpoint=path).models[path.stem]
    ctx = model.context
    settings = load_recipe("standard").settings(path.stem)
    assert ctx.family == path.stem
    assert (ctx.sensor, ctx.embodiment) == (settings["sensor"], settings["embodiment"])
    assert ctx.image_size == (settings["image_size"],) * 2
    assert model.checkpoint.storage_dtype == "float16"
    # The family's own recipe settings (chosen on the tuning protocol) are part of its recipe.
    expected = with_overrides(cls.policy_config, "policy", cls.family_settings.get(path.stem))
    saved = model.checkpoint.configs["policy"]
    saved = saved.get("policy", saved)["observation"]  # a policy wrapping the core's, or the core's
    legacy = {k: v for k, v in LEGACY_OBSERVATION.items() if k not in saved}
    if legacy:  # trained before these fields existed: it runs as it was trained
        assert model.normalizer.clip == legacy.get("clip_observations", False)
        obs = dataclasses.replace(expected.observation, **legacy)
        expected = dataclasses.replace(expected, observation=obs)
    assert model.config == expected, f"{path} was trained with another config"


def test_committed_checkpoints_fit_the_size_budget():
    total = sum(
        p.stat().st_size
        for name in LADDER
        if LEARNED.get(name) is not None
        for p in LEARNED[name].checkpoint_dir.glob("*.pt")
    )
    assert total / 1e6 <= COMMITTED_LIMIT_MB
