"""Pinhole cameras: MuJoCo's camera model as intrinsics, and points projected onto an image.

A MuJoCo camera looks along its frame's -z axis with x to the image's right and y up; its
vertical field of view ``fovy`` spans the image height, and pixels are square. For an image of
``width`` x ``height`` pixels the focal length in pixels is ``f = (height / 2) / tan(fovy / 2)``
and the principal point is the image centre, so a point at ``(x, y, z)`` in the camera frame
(``z < 0`` in front of it) lands at column ``u = width / 2 + f * x / -z`` and row
``v = height / 2 - f * y / -z`` (rows counted from the top, as rendered images are stored).
Pixel ``(i, j)`` of an image covers ``u`` in ``[j, j + 1)``, so its centre is ``u = j + 0.5``.

The wrist camera rides on the hand, so its pose at any step is the TCP pose composed with a fixed
mount (:func:`camera_mount`), which is what lets a model project recorded end-effector positions
onto the image of the current step from proprioception alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of a MuJoCo camera rendered at ``width`` x ``height`` pixels."""

    fovy_deg: float
    width: int
    height: int

    @property
    def focal_px(self) -> float:
        return (self.height / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)

    def matrix(self) -> np.ndarray:
        """The 3 x 3 intrinsic matrix K of the OpenCV convention (x right, y down, z forward)."""
        f = self.focal_px
        return np.array([[f, 0.0, self.width / 2.0], [0.0, f, self.height / 2.0], [0, 0, 1.0]])

    def project(
        self, points: np.ndarray, cam_pos: np.ndarray, cam_rot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(u, v)`` (..., 2) and depths in front of the camera (..., ) of world points
        (..., 3), for a camera at ``cam_pos`` with rotation ``cam_rot`` (camera axes as columns,
        MuJoCo's ``cam_xmat``). Points behind the camera get a depth <= 0 and meaningless pixels."""
        local = (np.asarray(points, np.float64) - cam_pos) @ np.asarray(cam_rot, np.float64)
        depth = -local[..., 2]
        safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
        f = self.focal_px
        u = self.width / 2.0 + f * local[..., 0] / safe
        v = self.height / 2.0 - f * local[..., 1] / safe
        return np.stack([u, v], axis=-1), depth


def model_camera(model: mujoco.MjModel, name: str, width: int, height: int) -> PinholeCamera:
    """The intrinsics of camera ``name`` of a compiled model at ``width`` x ``height``."""
    return PinholeCamera(float(model.cam_fovy[model.camera(name).id]), int(width), int(height))


@dataclass(frozen=True)
class CameraMount:
    """A camera fixed to a moving frame: its position ``pos`` and rotation ``rot`` in that frame."""

    pos: np.ndarray
    rot: np.ndarray

    def pose(self, frame_pos: np.ndarray, frame_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera's world pose when the frame is at ``frame_pos`` with rotation ``frame_rot``
        (broadcasts over leading axes)."""
        frame_rot = np.asarray(frame_rot, np.float64)
        pos = np.asarray(frame_pos, np.float64) + frame_rot @ self.pos
        return pos, frame_rot @ self.rot


def camera_mount(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: str,
    frame_pos: np.ndarray,
    frame_rot: np.ndarray,
) -> CameraMount:
    """The mount of ``camera`` on a frame whose current world pose is given (e.g. the TCP's),
    read from the simulation after ``mj_forward`` (``data.cam_xpos`` / ``cam_xmat``)."""
    cid = model.camera(camera).id
    frame_rot = np.asarray(frame_rot, np.float64)
    pos = frame_rot.T @ (data.cam_xpos[cid] - np.asarray(frame_pos, np.float64))
    rot = frame_rot.T @ data.cam_xmat[cid].reshape(3, 3)
    return CameraMount(pos, rot)


def rotation_from_columns(col0: np.ndarray, col1: np.ndarray) -> np.ndarray:
    """The rotation matrix (..., 3, 3) whose first two columns are given (the proprioception's
    orientation), re-orthonormalised by Gram-Schmidt (recorded float32 columns drift slightly)."""
    a = np.asarray(col0, np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = np.asarray(col1, np.float64)
    b = b - (a * b).sum(-1, keepdims=True) * a
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([a, b, np.cross(a, b)], axis=-1)
