"""Point clouds from the wrist depth camera: back-projection inverts the pinhole projection,
a known plane comes back as that plane, and the env's depth frame gives the table top at z = 0."""

import gymnasium as gym
import numpy as np
import pytest

from vtbench.sim.camera import CameraMount, PinholeCamera, camera_mount
from vtbench.sim.pointcloud import (
    PointCloudConfig,
    backproject,
    calibrated_camera,
    farthest_point_indices,
    point_cloud,
)

CAMERA = PinholeCamera(fovy_deg=58.0, width=48, height=40)


def plane_depth(camera, cam_pos, cam_rot, normal, offset):
    """The z-depth image of the plane {x : normal . x = offset} seen by a camera (analytic)."""
    f = camera.focal_px
    j, i = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    rays = np.stack(
        [(j - camera.width / 2) / f, -(i - camera.height / 2) / f, -np.ones_like(j)], -1
    )
    world_rays = rays @ cam_rot.T
    t = (offset - normal @ cam_pos) / (world_rays @ normal)
    return t  # rays have unit -z component, so the ray parameter is the depth along the axis


def tilted(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_back_projection_inverts_the_projection_and_recovers_a_tilted_plane():
    cam_pos, cam_rot = np.array([0.02, -0.01, 0.3]), tilted(0.3)
    normal, offset = np.array([0.1, 0.05, 1.0]) / np.linalg.norm([0.1, 0.05, 1.0]), 0.01
    depth = plane_depth(CAMERA, cam_pos, cam_rot, normal, offset)
    world = cam_pos + backproject(depth, CAMERA) @ cam_rot.T
    np.testing.assert_allclose(world @ normal, offset, atol=1e-12)
    uv, d = CAMERA.project(world, cam_pos, cam_rot)
    j, i = np.meshgrid(np.arange(CAMERA.width) + 0.5, np.arange(CAMERA.height) + 0.5)
    np.testing.assert_allclose(uv, np.stack([j, i], -1).reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(d, depth.reshape(-1), atol=1e-12)


@pytest.mark.parametrize("sampler", ["fps", "random"])
def test_a_cloud_has_a_fixed_size_lies_in_its_box_and_is_seeded(sampler):
    # A camera on the hand looking along the approach axis (its -z = TCP +z), tilted a little.
    mount = CameraMount(np.array([0.0, 0.06, -0.02]), np.diag([1.0, -1.0, -1.0]) @ tilted(0.2))
    tcp_pos, tcp_rot = np.array([0.0, 0.0, 0.15]), np.diag([1.0, -1.0, -1.0])  # looking down
    cam_pos, cam_rot = mount.pose(tcp_pos, tcp_rot)
    depth = plane_depth(CAMERA, cam_pos, cam_rot, np.array([0.0, 0.0, 1.0]), 0.0)
    config = PointCloudConfig(
        points=256, sampler=sampler, frame="world", box_min=(-1, -1, -0.01), box_max=(1, 1, 0.01)
    )

    def cloud(seed):
        return point_cloud(
            depth, CAMERA, mount, tcp_pos, tcp_rot, np.random.default_rng(seed), config
        )

    pts, valid = cloud(0)
    assert pts.shape == (256, 3) and pts.dtype == np.float32 and valid.all()
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-6)  # the table plane
    assert np.array_equal(pts, cloud(0)[0]) and not np.array_equal(pts, cloud(1)[0])
    assert len(np.unique(pts, axis=0)) == 256  # 1,920 pixels: no repeats needed
    empty = PointCloudConfig(points=8, frame="world", box_min=(5, 5, 5), box_max=(6, 6, 6))
    pts, valid = point_cloud(
        depth, CAMERA, mount, tcp_pos, tcp_rot, np.random.default_rng(0), empty
    )
    assert pts.shape == (8, 3) and not valid.any()


def test_farthest_point_sampling_takes_the_farthest_point_at_every_step():
    """Each chosen point is the one farthest from all chosen before it (the definition, by brute
    force), starting from the seeded random point."""
    points = np.random.default_rng(3).normal(size=(300, 3))
    idx = farthest_point_indices(points, 40, np.random.default_rng(5))
    assert idx[0] == np.random.default_rng(5).integers(300) and len(set(idx)) == 40
    for k in range(1, 40):
        gaps = np.linalg.norm(points[:, None] - points[idx[:k]][None], axis=-1).min(1)
        assert idx[k] == int(np.argmax(gaps))


def test_farthest_point_sampling_spreads_over_the_surface():
    """Near pixels are dense; FPS covers the plane more evenly than a random choice."""
    mount = CameraMount(np.zeros(3), np.eye(3))
    cam_rot = tilted(1.0)  # grazing view: pixel density varies a lot over the plane
    depth = plane_depth(CAMERA, np.array([0, 0, 0.2]), cam_rot, np.array([0, 0, 1.0]), 0.0)
    config = dict(points=64, frame="world", box_min=(-1, -2, -0.01), box_max=(1, 2, 0.01))
    spread = {}
    for sampler in ("fps", "random"):
        pts, _ = point_cloud(
            depth,
            CAMERA,
            mount,
            np.array([0, 0, 0.2]),
            cam_rot,
            np.random.default_rng(0),
            PointCloudConfig(sampler=sampler, **config),
        )
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(64) * 9
        spread[sampler] = gaps.min(1).mean()  # mean nearest-neighbour distance
    assert spread["fps"] > 1.5 * spread["random"]


def test_the_env_depth_frame_gives_the_table_top_at_z_0():
    """Through the calibration the agent is given (EpisodeSpec.wrist_camera): the mount equals
    the live camera pose relative to the TCP, and the table top comes back at z = 0."""
    import vtbench  # noqa: F401  (registers the envs)
    from vtbench.agents.protocol import episode_spec

    env = gym.make("VT-Grasp-v0", obs_mode="all", image_size=64)
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    tcp_pos, tcp_rot = base.embodiment.tcp_pose(base.data)
    camera, mount = calibrated_camera(episode_spec(env).wrist_camera, 64, 64)
    live = camera_mount(base.model, base.data, base._cameras["rgb_wrist"], tcp_pos, tcp_rot)
    np.testing.assert_allclose(mount.pos, live.pos, atol=1e-12)
    np.testing.assert_allclose(mount.rot, live.rot, atol=1e-12)
    config = PointCloudConfig(
        points=512, frame="world", box_min=(-0.5, -0.5, -0.05), box_max=(0.5, 0.5, 0.003)
    )
    pts, valid = point_cloud(
        obs["depth_wrist"], camera, mount, tcp_pos, tcp_rot, np.random.default_rng(0), config
    )
    env.close()
    assert valid.all()
    assert np.median(np.abs(pts[:, 2])) < 1e-3  # the table's top is the plane z = 0
    with pytest.raises(ValueError, match="re-collect"):
        calibrated_camera({}, 64, 64)


def test_a_training_sample_holds_the_cloud_the_runtime_builds_from_the_same_frame(
    probe_all_dataset,
):
    """Collected with the depth camera, a window's clouds are those the agent builds from the
    recorded frame with the episode's calibration and seed: bit-equal."""
    from vtbench.data.torch_dataset import WindowDataset
    from vtbench.sim.pointcloud import episode_cloud

    config = PointCloudConfig(points=64, sampler="fps")
    ds = WindowDataset(
        probe_all_dataset,
        None,
        visual_keys=(),
        tactile_keys=(),
        normalize=False,
        point_cloud=config,
    )
    sample = ds[3]
    assert sample["point_cloud"].shape == (2, 64, 3)
    ep = ds.episodes[ds.samples[3][0]]
    step = int(sample["visual_steps"][-1])
    depth = ep.streams["depth_wrist"].at(np.array([step]))[0]
    proprio = ep.streams["proprio"].at(np.array([step]))[0]
    runtime = episode_cloud(
        depth, proprio, ep.attrs["wrist_camera"], ep.attrs["seed"], step, config
    )
    assert np.array_equal(sample["point_cloud"][-1].numpy(), runtime)
