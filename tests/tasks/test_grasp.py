"""VT-Grasp-v0: failure rules, the force band, the expert, and user errors."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from vtbench.tasks.grasp.task import EVAL_FRUITS, FRUITS, GraspTask

import vtbench  # noqa: F401  (registers the envs)
from vtbench.agents.protocol import episode_spec
from vtbench.core.errors import UnknownNameError


def make(fruit="blueberry", **kw):
    return gym.make("VT-Grasp-v0", object=fruit, obs_mode="tactile", privileged=True, **kw)


def run(env, seed=0, override=None, max_steps=600):
    """Runs the expert; ``override(expert, obs, info)`` may return an action that replaces its own.

    Returns the final info and the list of per-step infos.
    """
    expert = env.unwrapped.task.expert()
    obs, info = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    infos = []
    for _ in range(max_steps):
        action = expert.act(obs)
        if override is not None:
            replaced = override(expert, obs, info)
            if replaced is not None:
                action = replaced
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return info, infos


def width_action(width):
    a = np.zeros(7, np.float32)
    a[6] = 2.0 * width - 1.0
    return a


@pytest.mark.parametrize("fruit", [*EVAL_FRUITS, "cherry"])
def test_expert_lifts_and_holds_every_fruit(fruit):
    env = make(fruit)
    info, infos = run(env, seed=3)
    assert info["success"] and info["fail"] == "", info
    assert info["progress"] == pytest.approx(1.0)
    peak = max(i["grip_force"] for i in infos)
    assert FRUITS[fruit].slip_force_n < peak < 0.7 * FRUITS[fruit].crush_force_n


def test_the_experts_grip_command_is_a_function_of_the_observation(stateless_width_check):
    """While it closes and squeezes, the expert's width command depends on the observation (and
    its seeded target), not on its history. An expert that steps or integrates its own command
    fails this."""

    def prepare(fresh, first, phase):
        fresh.set_phase(phase)
        fresh.settled = 0

    info, checked = stateless_width_check(make("strawberry"), 2, ("close", "squeeze"), prepare)
    assert info["success"] and checked >= 5, (info, checked)


def test_squeezing_hard_crushes_and_marks_the_fruit():
    env = make("cherry_tomato")
    task = env.unwrapped.task
    model = env.unwrapped.model
    # Once the expert feels the fruit, slam the fingers shut.
    info, infos = run(
        env,
        seed=1,
        override=lambda e, o, i: width_action(0.0) if e.phase in ("squeeze", "lift") else None,
    )
    assert info["fail"] == "crushed" and not info["success"]
    assert max(i["grip_force"] for i in infos) > FRUITS["cherry_tomato"].crush_force_n
    # Visibly damaged: the intact geom is hidden, a flattened darker twin is shown.
    assert model.geom_rgba[task.geom, 3] == 0.0
    assert model.geom_rgba[task.crushed_geom, 3] == 1.0
    size = model.geom_size[task.crushed_geom]
    assert size.min() < 0.5 * size.max()
    # ... and restored at the next reset.
    env.reset(seed=2)
    assert model.geom_rgba[task.geom, 3] == 1.0 and model.geom_rgba[task.crushed_geom, 3] == 0.0


def test_too_weak_a_grip_slips_and_makes_no_progress():
    env = make("strawberry")
    state = {}

    def barely_touch(expert, obs, info):
        if expert.phase == "close":  # close slowly, so that the first touch is a light one
            state["width"] = state.get("width", float(obs["proprio"][9])) - 0.0015
            return width_action(state["width"])
        if expert.phase in ("squeeze", "lift", "hold"):
            # hold the width at which the pads first felt it: a touch, no squeeze
            a = width_action(state.setdefault("touch", float(obs["proprio"][9])))
            a[2] = 0.12  # lift at 1.2 mm per step
            return a
        return None

    info, infos = run(env, seed=4, override=barely_touch)
    assert info["fail"] == "slipped", info["fail"]
    assert max(i["progress"] for i in infos) < 0.1
    assert max(i["grip_force"] for i in infos) < 0.5 * FRUITS["strawberry"].crush_force_n


def test_opening_after_the_lift_drops_the_fruit():
    env = make("grape")

    def let_go(expert, obs, info):
        return width_action(1.0) if info.get("height", 0.0) > 0.03 else None

    info, _ = run(env, seed=5, override=let_go)
    assert info["fail"] == "dropped" and not info["success"]


def test_force_band_between_slip_and_crush():
    """Fixed squeezes past first contact: too little slips, the band lifts, too much crushes."""
    outcomes = {}
    for extra in (0.002, 0.03, 0.2):
        env = make("cherry")
        state = {}

        def fixed_squeeze(expert, obs, info, extra=extra, state=state):
            if expert.phase == "close":  # close slowly: the squeeze starts at a light touch
                state["closing"] = state.get("closing", float(obs["proprio"][9])) - 0.0015
                return width_action(state["closing"])
            if expert.phase in ("squeeze", "lift", "hold"):
                state.setdefault("width", float(obs["proprio"][9]) - extra)
                state["steps"] = state.get("steps", 0) + 1
                a = np.zeros(7, np.float32)
                a[2] = 0.12 if state["steps"] > 20 else 0.0
                a[6] = 2.0 * state["width"] - 1.0
                return a
            return None

        info, _ = run(env, seed=6, override=fixed_squeeze, max_steps=400)
        outcomes[extra] = info
    assert outcomes[0.002]["fail"] == "slipped"
    assert outcomes[0.03]["success"]
    assert outcomes[0.2]["fail"] == "crushed"


def test_crush_filter_ignores_a_one_step_spike():
    env = make("blueberry")
    env.reset(seed=0)
    base = env.unwrapped
    task = base.task
    crush = FRUITS["blueberry"].crush_force_n
    pads = [
        SimpleNamespace(normal_force=0.0, contact_body=task.body, site=p.site)
        for p in base.sensor.pads
    ]
    scene = SimpleNamespace(sensor=SimpleNamespace(pads=pads), embodiment=base.embodiment)

    def judge(force):
        for p in pads:
            p.normal_force = force
        task.after_sensing(base.model, base.data, scene)
        return task.evaluate(base.model, base.data, scene)

    assert judge(0.5).fail == ""
    assert judge(2.0 * crush).fail == ""  # one step over: a spike
    assert judge(0.5).fail == ""
    assert judge(1.1 * crush).fail == ""
    assert judge(1.1 * crush).fail == ""
    assert judge(1.1 * crush).fail == "crushed"  # three in a row


def test_tacumi_embodiment_and_other_sensor():
    info, _ = run(make("blueberry", embodiment="tacumi"), seed=7)
    assert info["success"], info["fail"]
    info, _ = run(make("grape", sensor="gelsight_mini"), seed=8)
    assert info["success"], info["fail"]


def test_unknown_fruit_lists_the_valid_ones():
    with pytest.raises(UnknownNameError) as err:
        make("banana")
    for name in FRUITS:
        assert name in str(err.value)
    with pytest.raises(ValueError, match="placement_range_m"):
        make(placement_range_m=1.0)


def test_object_sets_and_determinism():
    assert set(GraspTask.eval_objects) <= set(GraspTask.train_objects) == set(FRUITS)
    env = make("strawberry")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    np.testing.assert_array_equal(a["privileged"], b["privileged"])
