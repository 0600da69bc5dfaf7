"""The wrist force/torque stream: its sign conventions on the probe bench (press, slide, twist)
and in the envs (a grasped object's weight, determinism, the other streams untouched)."""

import gymnasium as gym
import numpy as np
import pytest

from vtbench.sensors.probe import BenchConfig, ProbeBench
from vtbench.sim.contacts import ContactForces
from vtbench.sim.wrench import WristWrench


def bench_wrench(bench: ProbeBench) -> tuple[np.ndarray, np.ndarray]:
    """The bench gripper's wrench in world axes about the pad's centre, and in its TCP frame."""
    m, d = bench.model, bench.data
    sensor = WristWrench(m, bench.names.hand_body)
    contacts = ContactForces(m, d)
    site = m.site(bench.names.tcp_site).id
    tcp_pos, tcp_mat = d.site_xpos[site], d.site_xmat[site].reshape(3, 3)
    return sensor.world_wrench(contacts, bench.pad_pos), sensor.read(contacts, tcp_pos, tcp_mat)


@pytest.fixture
def bench():
    b = ProbeBench(BenchConfig(indenter="sphere"))  # one contact: settles to the commanded force
    b.reset()
    return b


def test_a_press_reads_the_pressing_force_pushing_the_pad_down(bench):
    """The indenter pushes down on the upward-facing pad with 2 N: the world exerts (0, 0, -2) N
    on the gripper, and the TCP-frame reading is that force in the TCP's axes."""
    bench.press(2.0, steps=80)
    world, tcp = bench_wrench(bench)
    np.testing.assert_allclose(world[:3], [0.0, 0.0, -2.0], atol=0.05)
    m, d = bench.model, bench.data
    rot = d.site_xmat[m.site(bench.names.tcp_site).id].reshape(3, 3)
    np.testing.assert_allclose(rot @ tcp[:3], world[:3], atol=1e-9)
    assert np.linalg.norm(tcp[:3]) == pytest.approx(2.0, abs=0.05)


def test_nothing_touching_reads_zero(bench):
    world, tcp = bench_wrench(bench)
    assert np.array_equal(world, np.zeros(6)) and np.array_equal(tcp, np.zeros(6))


@pytest.mark.parametrize("distance", [3e-3, -3e-3])
def test_a_slide_drags_the_pad_along_the_indenters_motion(bench, distance):
    """Friction of an indenter sliding along pad x pulls the pad along its motion."""
    bench.slide(2.0, distance, steps=40)
    world, _ = bench_wrench(bench)
    direction = bench.pad_axes_world()[:, 0] * np.sign(distance)
    along = float(world[:3] @ direction)
    assert 0.2 < along <= 2.0 * 1.05  # friction coefficient 1 at 2 N: up to 2 N
    assert world[2] == pytest.approx(-2.0, abs=0.2)


@pytest.mark.parametrize("angle", [0.2, -0.2])
def test_a_twist_turns_the_pad_with_the_indenter(angle):
    """Twisting the pressed flat punch about the pad normal (world z) applies a torque of the
    twist's sign about that normal to the gripper."""
    bench = ProbeBench(BenchConfig(indenter="flat"))
    bench.reset()
    bench.twist(3.0, angle, steps=40)
    world, _ = bench_wrench(bench)
    assert np.sign(world[5]) == np.sign(angle) and abs(world[5]) > 1e-4


def test_the_env_stream_is_off_by_default_on_in_all_and_leaves_other_streams_unchanged():
    import vtbench  # noqa: F401  (registers the envs)

    def run(**kw):
        env = gym.make("VT-Probe-v0", obs_mode="tactile", **kw)
        obs, _ = env.reset(seed=5)
        frames = [obs]
        for _ in range(30):
            obs, _, terminated, truncated, _ = env.step(
                np.array([0, 0, -0.6, 0, 0, 0, 0], np.float32)
            )
            frames.append(obs)
            if terminated or truncated:
                break
        env.close()
        return frames

    plain, with_wrench, again = run(), run(wrench=True), run(wrench=True)
    assert "wrench" not in plain[0] and with_wrench[0]["wrench"].shape == (6,)
    for a, b, c in zip(plain, with_wrench, again, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)  # the noise has its own stream
        assert np.array_equal(b["wrench"], c["wrench"])  # seeded
    # Moving down into the box along the approach axis: the box pushes the hand back, Fz < 0.
    fz = [f["wrench"][2] for f in with_wrench]
    assert min(fz) < -1.0 and max(fz) < 0.5
    env = gym.make("VT-Probe-v0", obs_mode="all", image_size=32)
    assert "wrench" in env.observation_space.spaces
    env.close()
