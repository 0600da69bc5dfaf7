"""The pads' vectorised contact read-out agrees with MuJoCo's own per-contact force."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import vtbench
from vtbench.agents.protocol import episode_spec
from vtbench.sim.contacts import ContactForces


def reference(model, data, geom: int) -> tuple[np.ndarray, int]:
    """Net world force on ``geom`` and the body pressing hardest, contact by contact."""
    f6, total, best_body, best_n = np.zeros(6), np.zeros(3), -1, 0.0
    for i in range(data.ncon):
        c = data.contact[i]
        if geom not in (c.geom1, c.geom2):
            continue
        other, sign = (c.geom2, -1.0) if c.geom1 == geom else (c.geom1, 1.0)
        mujoco.mj_contactForce(model, data, i, f6)
        total += sign * (c.frame.reshape(3, 3).T @ f6[:3])
        if f6[0] > best_n:
            best_n, best_body = f6[0], int(model.geom_bodyid[other])
    return total, best_body


@pytest.mark.parametrize("cone", ["elliptic", "pyramidal"])
@pytest.mark.parametrize("env_id", vtbench.env_ids())
def test_pad_forces_match_mj_contact_force(env_id, cone):
    # Driven by the task's expert, so the pads really hold or press the task's objects.
    env = gym.make(env_id, privileged=True)
    u = env.unwrapped
    if cone == "pyramidal":
        u.model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    obs, _ = env.reset(seed=3)
    expert = u.task.expert()
    expert.reset(episode_spec(env), 3)
    checked = 0
    for _ in range(120):
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        contacts = ContactForces(u.model, u.data)
        # What the env shares with the sensor and the task is this step's read-out.
        np.testing.assert_array_equal(u.scene.contacts.force, contacts.force)
        np.testing.assert_array_equal(u.scene.contacts.geom1, contacts.geom1)
        for pad in u.sensor.pads:
            want, want_body = reference(u.model, u.data, pad.gel_geom)
            got, got_body = contacts.on_geom(u.model, pad.gel_geom)
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
            assert got_body == want_body
            checked += want_body >= 0
        if terminated or truncated:
            break
    env.close()
    assert checked > 0


def test_between_selects_the_contacts_of_two_geom_sets():
    env = gym.make("VT-Probe-v0", privileged=True)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = u.task.expert()
    expert.reset(episode_spec(env), 0)
    pads = np.zeros(u.model.ngeom, bool)
    pads[[p.gel_geom for p in u.sensor.pads]] = True
    seen = 0
    for _ in range(150):
        obs, *_ = env.step(expert.act(obs))
        c = u.scene.contacts
        idx, pad_first = c.between(pads, ~pads)
        want = [i for i in range(len(c)) if pads[c.geom1[i]] != pads[c.geom2[i]]]
        assert idx.tolist() == want
        assert pad_first.tolist() == [bool(pads[c.geom1[i]]) for i in want]
        seen += len(want)
    env.close()
    assert seen > 0
