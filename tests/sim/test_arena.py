"""The shared physics step: set-point hold and ramp, and the per-task choice of it."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import vtbench
from vtbench.core.registry import get_task
from vtbench.sim.arena import PhysicsConfig, physics_step

SUBSTEPS = 10
DT = 0.001
MASS = 2.0

# A free slider driven by a force motor (force = ctrl), no gravity, no damping: its velocity after a
# control step is the impulse of the set-points the substeps saw, divided by the mass.
SLIDER = f"""
<mujoco>
  <option timestep="{DT}" gravity="0 0 0" integrator="Euler"/>
  <worldbody>
    <body>
      <joint name="x" type="slide" axis="1 0 0"/>
      <geom type="box" size=".1 .1 .1" mass="{MASS}" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><motor joint="x" gear="1"/></actuator>
</mujoco>
"""


def slider():
    model = mujoco.MjModel.from_xml_string(SLIDER)
    return model, mujoco.MjData(model)


def test_hold_applies_the_new_set_point_from_the_first_substep():
    model, data = slider()
    data.ctrl[0] = 3.0
    assert physics_step(model, data, SUBSTEPS)
    assert data.qvel[0] == pytest.approx(3.0 * SUBSTEPS * DT / MASS, rel=1e-12)


def test_linear_ramps_from_the_previous_set_point_and_ends_on_the_new_one():
    model, data = slider()
    data.ctrl[0] = 3.0
    assert physics_step(model, data, SUBSTEPS, ctrl_from=np.array([1.0]))
    # Substep k (1..n) sees 1 + 2 k / n: the mean set-point over the step is 1 + (n + 1) / n.
    mean = 1.0 + 2.0 * (SUBSTEPS + 1) / (2 * SUBSTEPS)
    assert data.qvel[0] == pytest.approx(mean * SUBSTEPS * DT / MASS, rel=1e-12)
    assert data.ctrl[0] == 3.0


def test_linear_from_the_same_set_points_is_the_hold():
    held, ramped = slider(), slider()
    for _, data in (held, ramped):
        data.ctrl[0] = -0.7
    physics_step(*held, SUBSTEPS)
    physics_step(*ramped, SUBSTEPS, ctrl_from=ramped[1].ctrl.copy())
    assert np.array_equal(held[1].qpos, ramped[1].qpos)
    assert np.array_equal(held[1].qvel, ramped[1].qvel)


def test_unknown_interpolation_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"hold.*linear"):
        PhysicsConfig(setpoint_interpolation="cubic")


@pytest.mark.parametrize("env_id", vtbench.env_ids())
def test_env_steps_with_its_tasks_interpolation(env_id):
    env = gym.make(env_id, obs_mode="state").unwrapped
    assert env.physics.setpoint_interpolation == get_task(env.task.name).setpoint_interpolation
    env.close()
