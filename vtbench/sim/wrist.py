"""``vtbench render-wrist``: what the wrist camera sees in every env when the expert makes contact.

A vision policy learns from ``obs["rgb_wrist"]``, so the frame must hold the fingertips and the
workpiece rather than the embodiment's own links. MuJoCo's segmentation rendering labels every
pixel with the geom it shows; :func:`geom_roles` sorts the geoms into the embodiment's links (the
hand and every body it hangs from: arm links, flange, handheld device), the fingers (finger links
and pads) and the scene, and :func:`wrist_shares` turns a segmentation frame into pixel shares.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

SCENE, LINK, FINGER = 0, 1, 2
CONTROL_HZ = 60.0  # the envs' default control rate; the camera renders at it here


def geom_roles(model: mujoco.MjModel, hand_body: str, pad_bodies: tuple[str, ...]) -> np.ndarray:
    """Per-geom role: LINK (the hand and its ancestors), FINGER (subtrees holding a pad), SCENE."""
    hand = model.body(hand_body).id
    links = set()
    b = hand
    while b != 0:
        links.add(b)
        b = int(model.body_parentid[b])
    fingers = {int(model.body_parentid[model.body(p).id]) for p in pad_bodies}
    roles = np.full(model.ngeom, SCENE, np.int8)
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        while b != 0 and b not in fingers and b not in links:
            b = int(model.body_parentid[b])
        roles[g] = FINGER if b in fingers else LINK if b in links else SCENE
    return roles


@dataclass(frozen=True)
class WristShares:
    """Pixel shares of one wrist frame (fractions in [0, 1])."""

    link: float  # whole frame: the embodiment's own links
    own_top_half: float  # top half of the frame: links and fingers together
    finger_bottom_quarter: float  # bottom quarter of the frame: fingers


def wrist_shares(segmentation: np.ndarray, roles: np.ndarray) -> WristShares:
    """Shares from a ``mujoco.Renderer`` segmentation frame (H, W, 2: object id, object type)."""
    ids, types = segmentation[..., 0], segmentation[..., 1]
    is_geom = (types == mujoco.mjtObj.mjOBJ_GEOM) & (ids >= 0)
    role = np.full(ids.shape, SCENE, np.int8)
    role[is_geom] = roles[ids[is_geom]]
    h = role.shape[0]
    return WristShares(
        link=float((role == LINK).mean()),
        own_top_half=float((role[: h // 2] != SCENE).mean()),
        finger_bottom_quarter=float((role[h - h // 4 :] == FINGER).mean()),
    )


def geoms_around(model: mujoco.MjModel, data: mujoco.MjData, camera: str) -> list[str]:
    """Geoms whose bounding box (``geom_aabb``, in the geom's frame) holds the camera's centre.

    A box is at least as large as its geom, so an empty list means the camera body is in free
    space.
    """
    pos = data.cam_xpos[model.camera(camera).id]
    rot = data.geom_xmat.reshape(-1, 3, 3)
    local = np.einsum("gji,gj->gi", rot, pos - data.geom_xpos)  # R^T (p - x), per geom
    centre, half = model.geom_aabb[:, :3], model.geom_aabb[:, 3:]
    inside = np.all(np.abs(local - centre) <= half, axis=1)
    return [model.geom(g).name for g in np.flatnonzero(inside)]


@dataclass(frozen=True)
class WristFrame:
    """One wrist camera frame of an expert run and what its pixels show."""

    env_id: str
    embodiment: str
    step: int  # control step of the frame (the first with contact, or the last run)
    contact: bool
    rgb: np.ndarray
    shares: WristShares
    around: tuple[str, ...]  # geoms whose bounding box holds the camera (none for a sound mount)


def wrist_frame(
    env_id: str, embodiment: str, size: int, seed: int = 0, steps: int | None = None
) -> WristFrame:
    """Runs the env's scripted expert and returns the wrist frame of its first contact step.

    ``steps`` given: the frame after that many expert steps instead, contact or not. The episode's
    time limit ends the run if contact never comes. The camera renders every control step here
    (``camera_hz`` = ``control_hz``), so the frame and its segmentation show the same instant.
    """
    import gymnasium as gym

    from vtbench.agents.protocol import episode_spec

    env = gym.make(
        env_id,
        obs_mode="rgb_tactile",
        privileged=True,
        image_size=size,
        embodiment=embodiment,
        control_hz=CONTROL_HZ,
        camera_hz=CONTROL_HZ,
    )
    u = env.unwrapped
    names = u.scene.gripper
    roles = geom_roles(u.model, names.hand_body, names.pad_bodies)
    obs, info = env.reset(seed=seed)
    expert = u.task.expert()
    expert.reset(episode_spec(env), seed)
    step = 0
    while steps is None or step < steps:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        step += 1
        if (steps is None and info["contact"]) or terminated or truncated:
            break
    seg = mujoco.Renderer(u.model, size, size)
    seg.enable_segmentation_rendering()
    seg.update_scene(u.data, camera=names.wrist_camera)
    shares = wrist_shares(seg.render(), roles)
    seg.close()
    around = tuple(geoms_around(u.model, u.data, names.wrist_camera))
    frame = WristFrame(
        env_id, embodiment, step, bool(info["contact"]), obs["rgb_wrist"].copy(), shares, around
    )
    env.close()
    return frame


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render-wrist", help="draw every env's wrist camera frame at the expert's first contact"
    )
    p.add_argument("--embodiments", default="xarm7,tacumi", help="comma-separated embodiments")
    p.add_argument("--sizes", default="96,64", help="comma-separated image sizes (px)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("wrist.png"))
    p.set_defaults(func=run_render_wrist)


def run_render_wrist(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import vtbench

    env_ids = vtbench.env_ids()
    rows = [
        (emb, int(size)) for size in args.sizes.split(",") for emb in args.embodiments.split(",")
    ]
    fig, axes = plt.subplots(
        len(rows), len(env_ids), figsize=(1.9 * len(env_ids), 2.1 * len(rows)), squeeze=False
    )
    for r, (emb, size) in enumerate(rows):
        for c, env_id in enumerate(env_ids):
            f = wrist_frame(env_id, emb, size, args.seed)
            s = f.shares
            print(
                f"{env_id:>16} {emb:>7} {size:>3} px: step {f.step} (contact {f.contact}), "
                f"links {s.link:.1%}, own top half {s.own_top_half:.1%}, "
                f"fingers in bottom quarter {s.finger_bottom_quarter:.1%}, "
                f"camera inside {f.around or 'no geom'}"
            )
            ax = axes[r][c]
            ax.imshow(f.rgb, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{env_id.removeprefix('VT-').removesuffix('-v0')}, step {f.step}")
            if c == 0:
                ax.set_ylabel(f"{emb}, {size} px")
    fig.suptitle(f"obs['rgb_wrist'] at the expert's first contact step (seed {args.seed})")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    print(f"wrote {args.out}")
    return 0
