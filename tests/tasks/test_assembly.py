"""VT-Assembly-v0: geometry, grasp, failure rules, success rule, the expert, and user errors."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from vtbench.tasks.assembly.objects import OBJECTS, port_boxes
from vtbench.tasks.assembly.task import SUCCESS_STEPS, AssemblyConfig

import vtbench
from vtbench.agents.protocol import episode_spec
from vtbench.agents.scripted import shear_mean
from vtbench.core.errors import UnknownNameError


def make(obj="usb_red", **kw):
    return gym.make("VT-Assembly-v0", object=obj, obs_mode="tactile", privileged=True, **kw)


def grip_action(env, delta=(0.0, 0.0, 0.0)):
    """Moves the TCP by ``delta`` (m) and keeps the start squeeze."""
    a = np.zeros(7, np.float32)
    a[:3] = np.asarray(delta) / env.unwrapped.action_scale.max_translation_m
    a[6] = 2.0 * env.unwrapped._target_width - 1.0
    return np.clip(a, -1, 1)


def go_to(env, obs, goal_tip, tol=1e-4, max_steps=400):
    """Servoes the plug tip (privileged) to ``goal_tip`` at up to 1.5 mm per step."""
    for _ in range(max_steps):
        tip = obs["privileged"][:3]
        d = 0.3 * (np.asarray(goal_tip) - tip)
        n = np.linalg.norm(d)
        if n > 0.0015:
            d *= 0.0015 / n
        obs, _, term, trunc, info = env.step(grip_action(env, d))
        assert not (term or trunc), info["fail"]
        if np.linalg.norm(goal_tip - obs["privileged"][:3]) < tol:
            return obs
    raise AssertionError("did not reach the goal")


def axial_load(obs, base):
    """Tactile axial load (N) on the plug, as the expert reads it (xense calibration)."""
    d = shear_mean(obs["tactile_left"] - base[0])[0] + shear_mean(obs["tactile_right"] - base[1])[0]
    return -0.5 * d / 0.032


def press(env, obs, force, steps, offset=(0.004, 0.0)):
    """Puts the plug on the port face ``offset`` (m) beside the socket; holds ``force`` N.

    ``force=None`` pushes open loop (1 mm of command per step into the face).
    Returns the per-step infos.
    """
    est = obs["privileged"][9:12]
    true = est - env.unwrapped.task.est_error
    goal = true + np.array([offset[0], offset[1], 0.0015])
    obs = go_to(env, obs, goal)
    base = (obs["tactile_left"].copy(), obs["tactile_right"].copy())
    infos, depth = [], -1.0
    for _ in range(steps):
        if force is None:
            dz = -0.001
        else:
            f = axial_load(obs, base)
            dz = float(np.clip(3e-5 * (f - force), -4e-5, 1e-4))
            if f < 0.2:  # free: feel for the face slowly, slide down the socket faster
                dz = -1.5e-4 if depth > 5e-4 else -4e-5
        xy = np.clip(0.3 * (goal[:2] - obs["privileged"][:2]), -1e-4, 1e-4)
        obs, _, term, trunc, info = env.step(grip_action(env, (xy[0], xy[1], dz)))
        infos.append(info)
        depth = info["depth"]
        if term or trunc:
            break
    return infos


# -- user errors and configuration -----------------------------------------------------------


def test_unknown_object_lists_valid_names():
    with pytest.raises(UnknownNameError) as err:
        make("usb_green")
    msg = str(err.value)
    for name in OBJECTS:
        assert name in msg


def test_out_of_range_numbers_name_the_range():
    with pytest.raises(ValueError, match="allowed range"):
        AssemblyConfig(clearance_m=0.002)
    with pytest.raises(ValueError, match="allowed range"):
        make(height_offset=0.5)


def test_object_sets_follow_the_paper():
    task = gym.spec("VT-Assembly-v0")
    assert task is not None
    cls = vtbench.get_task("assembly")
    assert set(cls.eval_objects) == {"usb_red", "usb_silver"}
    assert len(cls.train_objects) == 6 and set(cls.eval_objects) <= set(cls.train_objects)
    assert AssemblyConfig().object == "usb_red"


# -- geometry ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_socket_boxes_tile_the_slab_and_leave_the_holes_open(name):
    holes = OBJECTS[name].holes(0.25e-3)
    boxes, floor, (x0, x1, y0, y1) = port_boxes(holes, depth=0.01)
    area = sum(4 * h[0] * h[1] for _, h in boxes)
    hole_area = sum(4 * hx * hy for _, _, hx, hy in holes)
    assert area == pytest.approx((x1 - x0) * (y1 - y0) - hole_area, rel=1e-9)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(x0, x1, 4000), rng.uniform(y0, y1, 4000)])

    def inside_box(p):
        return any(np.all(np.abs(p - np.array(c[:2])) < np.array(h[:2])) for c, h in boxes)

    for p in pts[:400]:
        in_hole = any(abs(p[0] - cx) < hx and abs(p[1] - cy) < hy for cx, cy, hx, hy in holes)
        assert in_hole != inside_box(p)
    assert floor[0][2] < -0.01 + 1e-12


def test_socket_clearance_is_sub_millimetre():
    env = make()
    env.reset(seed=0)
    task = env.unwrapped.task
    pin = OBJECTS["usb_red"].pins[0]
    hx, hy = pin.half[0] + task.config.clearance_m, pin.half[1] + task.config.clearance_m
    assert 2 * (hx - pin.half[0]) < 1e-3 and 2 * (hy - pin.half[1]) < 1e-3


# -- grasp, privileged, determinism -----------------------------------------------------------


def test_plug_is_held_by_friction_and_observations_are_deterministic():
    env = make()
    m = env.unwrapped.model
    task = env.unwrapped.task
    # Nothing welds the plug: a free joint and no equality constraint at all.
    assert m.jnt_type[m.body_jntadr[task.body]] == mujoco.mjtJoint.mjJNT_FREE
    assert m.neq == 0
    obs1, _ = env.reset(seed=5)
    obs2, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs1["privileged"], obs2["privileged"])
    assert obs1["privileged"].shape == (21,)
    for _ in range(30):
        _, _, term, trunc, info = env.step(grip_action(env))
    assert not term and not trunc
    pads = env.unwrapped.sensor.pads
    assert all(p.in_contact and p.contact_body == task.body for p in pads)
    assert info["contact_area"] < 0.15  # the rib contacts are small
    err = task.est_error
    assert 0 < np.linalg.norm(err) <= task.config.estimate_error_m + 1e-12


def test_opening_the_gripper_drops_the_plug():
    env = make()
    env.reset(seed=1)
    a = grip_action(env)
    a[6] = 1.0  # fully open
    for _ in range(60):
        _, _, term, _, info = env.step(a)
        if term:
            break
    assert info["fail"] == "dropped" and not info["success"]


# -- failure rules and the force band ---------------------------------------------------------


def test_pushing_a_misaligned_plug_steadily_jams():
    env = make("usb_red")
    obs, _ = env.reset(seed=2)
    infos = press(env, obs, force=3.0, steps=120)
    assert infos[-1]["fail"] == "jammed"
    assert infos[-1]["progress"] < 0.05


def test_ramming_the_port_damages_the_sensor():
    env = make("usb_silver")
    obs, _ = env.reset(seed=2)
    infos = press(env, obs, force=None, steps=60)
    assert infos[-1]["fail"] in ("sensor_damage", "jammed")
    assert max(i["max_deformation"] for i in infos) > 0.9 or infos[-1]["fail"] == "jammed"


def test_a_light_press_beside_the_socket_makes_no_progress():
    """Too soft / no search: a gentle press where the socket is not never inserts anything."""
    env = make("usb_red")
    obs, _ = env.reset(seed=2)
    infos = press(env, obs, force=1.0, steps=90, offset=(0.0015, 0.0))
    assert not any(i["success"] for i in infos) and infos[-1]["fail"] == ""
    assert max(i["progress"] for i in infos) < 0.05
    assert max(i["port_force"] for i in infos) > 0.5  # it was touching the face


def test_the_aligned_plug_goes_home_under_a_moderate_push():
    """Over the socket (within the clearance) the same gentle push inserts the plug."""
    env = make("usb_red", yaw_range_rad=0.0)
    obs, _ = env.reset(seed=2)
    infos = press(env, obs, force=1.5, steps=300, offset=(0.0, 0.0))
    assert infos[-1]["success"], infos[-1]["fail"]
    assert max(i["port_force"] for i in infos) < 2.5


def test_success_needs_full_depth_for_consecutive_steps():
    """Home needs full depth over the socket; depth beside the port (a dropped plug) is no
    progress."""
    env = make("usb_red")
    env.reset(seed=0)
    base = env.unwrapped
    m, d, task = base.model, base.data, base.task
    port_p, port_r = d.xpos[task.port_body].copy(), d.xmat[task.port_body].reshape(3, 3).copy()
    a = task.qadr
    L = task.obj.plug_length
    beside = 5e-3  # pin axis this far from the socket axis: on the table next to the port
    for depth, lateral, home in (
        (L - 2e-3, 0.0, False),
        (L - 0.2e-3, 0.0, True),
        (L, beside, False),
    ):
        task._home_steps = 0
        d.qpos[a : a + 3] = port_p + port_r @ np.array([lateral, 0.0, L - depth])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, port_r.reshape(-1))
        d.qpos[a + 3 : a + 7] = quat
        d.time += 1e-3  # a new state for the task's per-step cache
        mujoco.mj_forward(m, d)
        for _ in range(SUCCESS_STEPS):
            task.after_sensing(m, d, base.scene)
            ev = task.evaluate(m, d, base.scene)
        assert ev.extra["depth"] == pytest.approx(depth, abs=1e-9)
        assert ev.success == home
        assert ev.progress == pytest.approx(min(1.0, depth / L) if lateral == 0.0 else 0.0)


# -- perturbation -----------------------------------------------------------------------------


def test_vertical_displacement_moves_the_port_physically():
    env = make()
    obs, _ = env.reset(seed=0)
    z0 = float(obs["privileged"][11])
    env.unwrapped.perturb({"kind": "vertical_displacement", "distance_m": 0.02, "direction": "up"})
    for _ in range(40):
        obs, _, term, trunc, _ = env.step(grip_action(env))
        assert not (term or trunc)
    assert float(obs["privileged"][11]) - z0 == pytest.approx(0.02, abs=5e-4)


# -- the expert -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("obj", "seed"),
    [
        ("usb_red", 1),
        ("usb_silver", 1),
        ("usb_blue", 1),
        ("adapter_a", 1),
        ("adapter_b", 3),
        ("adapter_c", 1),
    ],
)
def test_expert_inserts_each_object(obj, seed):
    env = make(obj)
    expert = env.unwrapped.task.expert()
    obs, _ = env.reset(seed=seed)
    expert.reset(episode_spec(env), seed)
    for _ in range(700):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        if term or trunc:
            break
    assert info["success"], (obj, info["fail"], info["progress"])
    assert info["max_deformation"] < 1.0


def test_expert_recovers_from_the_port_dropping_mid_search():
    env = make("usb_silver")
    expert = env.unwrapped.task.expert()
    obs, _ = env.reset(seed=3)
    expert.reset(episode_spec(env), seed=3)
    touched, applied = None, False
    for _ in range(1200):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        if not applied and info["port_force"] > 0.3:
            touched = info["step"] if touched is None else touched
            if info["step"] >= touched + 30:
                env.unwrapped.perturb(
                    {
                        "kind": "vertical_displacement",
                        "distance_m": 0.02,
                        "direction": "down",
                        "duration_s": 0.25,
                    }
                )
                applied = True
        if term or trunc:
            break
    assert applied and info["success"], info["fail"]
