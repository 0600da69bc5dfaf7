"""Pinhole projection: a rendered point lands on the pixel the intrinsics predict, and the wrist
camera's pose follows from the TCP pose through its fixed mount."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vtbench.sim.camera import camera_mount, model_camera, rotation_from_columns

SCENE = """
<mujoco>
  <visual>
    <quality shadowsize="0"/><global offwidth="160" offheight="120"/>
    <headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <worldbody>
    <camera name="cam" pos="0.05 -0.02 0.6" xyaxes="1 0 0 0 0.94 0.34" fovy="55"/>
    <geom type="sphere" size="0.012" pos="{x} {y} {z}" rgba="1 0 0 1"
          contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("point", [(0.0, 0.0, 0.0), (0.08, 0.05, 0.02), (-0.1, 0.12, -0.05)])
def test_the_projection_of_a_rendered_point_is_its_pixel(point):
    model = mujoco.MjModel.from_xml_string(SCENE.format(x=point[0], y=point[1], z=point[2]))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, height=120, width=160) as renderer:
        renderer.update_scene(data, camera="cam")
        image = renderer.render()
    red = (image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80)
    assert red.sum() > 4, "the marker sphere is not in view"
    rows, cols = np.nonzero(red)
    seen = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
    cam = model_camera(model, "cam", 160, 120)
    cid = model.camera("cam").id
    pixel, depth = cam.project(
        np.array(point), data.cam_xpos[cid], data.cam_xmat[cid].reshape(3, 3)
    )
    assert depth > 0
    np.testing.assert_allclose(pixel, seen, atol=0.6)
    k = cam.matrix()
    assert k[0, 0] == pytest.approx(60.0 / np.tan(np.radians(27.5)))
    assert (k[0, 2], k[1, 2]) == (80.0, 60.0)


def test_the_wrist_camera_pose_follows_the_tcp_through_its_mount():
    """Mount read at reset; after the hand moves and turns, the TCP pose from the proprioception
    (position and two rotation columns) composed with the mount is where MuJoCo put the camera."""
    from vtbench.core.env import VTEnv

    env = VTEnv("probe", obs_mode="state")
    try:
        env.reset(seed=0)
        name = env.scene.gripper.wrist_camera
        mount = camera_mount(env.model, env.data, name, *env.embodiment.tcp_pose(env.data))
        for _ in range(20):
            obs, *_ = env.step(np.array([0.5, -0.3, 0.2, 0.3, 0.0, 0.4, 0.0], np.float32))
        p = obs["proprio"].astype(np.float64)
        pos, rot = mount.pose(p[:3], rotation_from_columns(p[3:6], p[6:9]))
        cid = env.model.camera(name).id
        np.testing.assert_allclose(pos, env.data.cam_xpos[cid], atol=1e-5)
        np.testing.assert_allclose(rot, env.data.cam_xmat[cid].reshape(3, 3), atol=1e-5)
    finally:
        env.close()
