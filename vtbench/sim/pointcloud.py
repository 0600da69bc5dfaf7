"""Point clouds from the wrist depth camera, the one helper agents and datasets share.

``obs["depth_wrist"]`` (``obs_mode="all"``) holds, per pixel, the depth along the camera's
optical axis in metres (MuJoCo's depth rendering). Back-projection inverts the pinhole model of
:mod:`vtbench.sim.camera`: pixel ``(i, j)`` at depth ``d`` is the camera-frame point
``((j + 0.5 - W / 2) d / f, -(i + 0.5 - H / 2) d / f, -d)`` (MuJoCo cameras look along -z). The
points are then moved into the TCP frame through the camera's fixed mount (or into the world
with the TCP pose as well), cropped to a box of that frame (the workspace: it drops the far
table and the background at the depth limit), and resampled to a fixed count, as point-cloud
encoders such as PointNet take a fixed-size set:

* ``"random"``: a seeded uniform choice (with replacement only when fewer points survive the
  crop);
* ``"fps"``: farthest-point sampling from a seeded first point, which spreads the points over
  the surface instead of following the pixel density (near surfaces cover more pixels).

An empty crop gives ``n`` copies of the frame's origin and a ``valid`` mask of zeros, so a batch
keeps its shape and a model can tell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vtbench.sim.camera import CameraMount, PinholeCamera, rotation_from_columns

SAMPLERS = ("random", "fps")


@dataclass(frozen=True)
class PointCloudConfig:
    """Which points to keep and how many (the workspace box is in the chosen frame, metres)."""

    points: int = 1024
    sampler: str = "fps"
    frame: str = "tcp"  # "tcp" or "world"
    box_min: tuple[float, float, float] = (-0.15, -0.15, -0.10)
    box_max: tuple[float, float, float] = (0.15, 0.15, 0.25)
    max_depth_m: float = 1.0  # beyond it a pixel is background


def calibrated_camera(
    calibration: dict, height: int, width: int
) -> tuple[PinholeCamera, CameraMount]:
    """The intrinsics and TCP-frame mount of a wrist-camera calibration (``EpisodeSpec.wrist_camera``,
    an episode's ``wrist_camera`` attribute) for frames of ``height`` x ``width``."""
    try:
        camera = PinholeCamera(float(calibration["fovy_deg"]), int(width), int(height))
        mount = CameraMount(
            np.asarray(calibration["mount_pos"], np.float64),
            np.asarray(calibration["mount_rot"], np.float64),
        )
    except KeyError as exc:
        raise ValueError(
            f"no wrist-camera calibration ({exc} missing): episodes recorded before it was kept "
            f"cannot be back-projected; re-collect them"
        ) from exc
    return camera, mount


def backproject(depth: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """Camera-frame points (H * W, 3) of a depth image (H, W), row-major."""
    h, w = depth.shape
    if (h, w) != (camera.height, camera.width):
        raise ValueError(
            f"depth image {w}x{h} does not match the camera's {camera.width}x{camera.height}"
        )
    f = camera.focal_px
    j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = np.asarray(depth, np.float64)
    x = (j - w / 2.0) * d / f
    y = -(i - h / 2.0) * d / f
    return np.stack([x, y, -d], axis=-1).reshape(-1, 3)


def farthest_point_indices(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` indices of ``points`` (m, 3), m >= n, by farthest-point sampling from a random start.

    The squared distances are summed over separate coordinate arrays into preallocated buffers:
    a row-wise ``sum(axis=1)`` of (m, 3) made the 512-point sampling of a 96 x 96 frame about ten
    times slower (255 against 23 ms), the cost of building a training set's clouds."""
    x, y, z = np.ascontiguousarray(np.asarray(points, np.float64).T)
    chosen = np.empty(n, np.int64)
    c = chosen[0] = rng.integers(len(x))
    dist = (x - x[c]) ** 2 + (y - y[c]) ** 2 + (z - z[c]) ** 2
    d, t = np.empty_like(dist), np.empty_like(dist)
    for k in range(1, n):
        c = chosen[k] = int(dist.argmax())
        np.subtract(x, x[c], out=d)
        np.multiply(d, d, out=d)
        for axis in (y, z):
            np.subtract(axis, axis[c], out=t)
            np.multiply(t, t, out=t)
            np.add(d, t, out=d)
        np.minimum(dist, d, out=dist)
    return chosen


def point_cloud(
    depth: np.ndarray,
    camera: PinholeCamera,
    mount: CameraMount,
    tcp_pos: np.ndarray,
    tcp_rot: np.ndarray,
    rng: np.random.Generator,
    config: PointCloudConfig = PointCloudConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """A fixed-size cloud (points, 3) float32 in the configured frame and its valid mask (points,).

    ``mount`` is the wrist camera's pose in the TCP frame (:func:`vtbench.sim.camera.camera_mount`),
    ``tcp_pos`` / ``tcp_rot`` the TCP's world pose (used for ``frame="world"``).
    """
    if config.sampler not in SAMPLERS:
        from vtbench.core.errors import unknown_name

        raise unknown_name("point-cloud sampler", config.sampler, SAMPLERS)
    cam = backproject(depth, camera)
    keep = (-cam[:, 2] > 1e-6) & (-cam[:, 2] < config.max_depth_m)
    pts = mount.pos + cam[keep] @ mount.rot.T  # TCP frame
    if config.frame == "world":
        pts = np.asarray(tcp_pos, np.float64) + pts @ np.asarray(tcp_rot, np.float64).T
    elif config.frame != "tcp":
        from vtbench.core.errors import unknown_name

        raise unknown_name("point-cloud frame", config.frame, ("tcp", "world"))
    inside = np.all((pts >= config.box_min) & (pts <= config.box_max), axis=1)
    pts = pts[inside]
    n = config.points
    if len(pts) == 0:
        return np.zeros((n, 3), np.float32), np.zeros(n, bool)
    if len(pts) < n:
        idx = np.concatenate([np.arange(len(pts)), rng.integers(len(pts), size=n - len(pts))])
    elif config.sampler == "fps":
        idx = farthest_point_indices(pts, n, rng)
    else:
        idx = rng.choice(len(pts), n, replace=False)
    return pts[idx].astype(np.float32), np.ones(n, bool)


def episode_cloud(
    depth: np.ndarray,
    proprio: np.ndarray,
    calibration: dict,
    seed: int,
    step: int,
    config: PointCloudConfig = PointCloudConfig(),
) -> np.ndarray:
    """The cloud of one recorded or live frame, as training and run time both build it: the
    TCP pose from the proprio vector (position, the rotation's first two columns), the sampling
    seeded by (episode seed, control step), so a runtime frame gives its training sample's cloud
    bit for bit. Returns (points, 3) float32 (an empty crop: zeros)."""
    p = np.asarray(proprio, np.float64)
    camera, mount = calibrated_camera(calibration, *np.shape(depth))
    rot = rotation_from_columns(p[3:6], p[6:9])
    rng = np.random.default_rng([int(seed), int(step), 0xC10D])
    pts, _ = point_cloud(depth, camera, mount, p[:3], rot, rng, config)
    return pts
