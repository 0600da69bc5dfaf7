"""The world model's data: standard episodes as latent sequences, cut into windows.

Each episode of a family's standard set is encoded once (:func:`encode_episode`) with the frozen
TactileVAE (both pads, latent means) and visual autoencoder (the wrist frame of each latent
step), beside what the loss and the condition need:

* latent step ``k`` covers control steps ``4k .. 4k+3`` (the four 60 Hz tactile frames of one
  15 Hz chunk step); its image is the camera frame of step ``4k``;
* ``dyn`` and ``amp`` (K, pads, h, w): the paper's weight maps. Per marker, ``||X_{t+1} - X_t||``
  and ``||X_t||`` of the raw field in mm (the sensor's unit; the markers' noise is about 0.01 mm
  and a firm contact moves them 0.3-1 mm, so the clip to [0, 1] only caps the hardest presses),
  averaged over the step's four frames and area-pooled to the latent map's resolution;
* ``proprio`` at every control step (TCP position and orientation), from which a window's
  condition takes the end-effector positions of its conditioning steps (:func:`encode_actions`).

A window (:class:`LatentWindows`) is ``history + horizon`` consecutive latent steps. Encodings
are cached under ``runs/cache/world_model`` keyed by the encoders' checkpoint hashes, so the
table, the trainer and its ablations read the same latents.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from vtbench.data import episode_file
from vtbench.data.tactile_clips import PAD_KEYS
from vtbench.data.torch_dataset import dataset_files
from vtbench.eval.protocols import FAMILIES
from vtbench.sim.camera import CameraMount, PinholeCamera, rotation_from_columns

IMAGE_KEY = "rgb_wrist"
FRAMES_PER_STEP = 4  # the TactileVAE's temporal compression
CACHE_DIR = Path("runs/cache/world_model")


@dataclass(frozen=True)
class WindowRecipe:
    """Which episodes and windows the world model trains and is measured on."""

    families: tuple[str, ...] = FAMILIES
    stride: int = 2  # latent steps between the starts of training windows
    held_out_episodes: int = 12  # per family, from its test split
    held_out_stride: int = 3


@dataclass
class EpisodeLatents:
    """One encoded episode (see the module docstring); arrays float16 except ``proprio``."""

    family: str
    name: str
    embodiment: str
    tactile: np.ndarray  # (K, pads, C, h, w)
    visual: np.ndarray  # (K, C_v, h_v, w_v)
    dyn: np.ndarray  # (K, pads, h, w)
    amp: np.ndarray  # (K, pads, h, w)
    proprio: np.ndarray  # (4K, 10)
    extra: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.tactile)


def weight_maps(fields: torch.Tensor, size: tuple[int, int]):
    """The dynamic and amplitude maps (pads, K, h, w) of raw fields (pads, 4K, rows, cols, 3) mm
    (see the module docstring)."""
    amp = fields.norm(dim=-1).clamp(0.0, 1.0)
    step = torch.zeros_like(amp)
    step[:, :-1] = (fields[:, 1:] - fields[:, :-1]).norm(dim=-1).clamp(0.0, 1.0)
    pads, t = amp.shape[:2]
    k = t // FRAMES_PER_STEP

    def pooled(m: torch.Tensor) -> torch.Tensor:
        m = m.reshape(pads, k, FRAMES_PER_STEP, *m.shape[2:]).mean(2)
        return F.adaptive_avg_pool2d(m.flatten(0, 1)[:, None], size)[:, 0].reshape(pads, k, *size)

    return pooled(step), pooled(amp)


@torch.no_grad()
def encode_episode(path: Path, family: str, vae, visual_ae, name: str = "") -> EpisodeLatents:
    """One standard episode as latents (see the module docstring)."""
    ep = episode_file.load_episode(path, (*PAD_KEYS, IMAGE_KEY, "proprio"), state=False)
    k = ep.n_steps // FRAMES_PER_STEP
    steps = np.arange(k * FRAMES_PER_STEP)
    fields = torch.from_numpy(np.stack([ep.streams[p].at(steps) for p in PAD_KEYS])).float()
    mean, _ = vae.encode(fields)  # (pads, K, C, h, w)
    images = torch.from_numpy(ep.streams[IMAGE_KEY].at(steps[::FRAMES_PER_STEP]))
    visual = torch.cat([visual_ae.encode(chunk)[0] for chunk in images.split(64)])
    dyn, amp = weight_maps(fields, tuple(mean.shape[-2:]))
    return EpisodeLatents(
        family=family,
        name=name or Path(path).name,
        embodiment=str(ep.attrs["embodiment"]),
        tactile=mean.transpose(0, 1).numpy().astype(np.float16),
        visual=visual.numpy().astype(np.float16),
        dyn=dyn.transpose(0, 1).numpy().astype(np.float16),
        amp=amp.transpose(0, 1).numpy().astype(np.float16),
        proprio=ep.streams["proprio"].at(steps).astype(np.float32),
    )


def file_sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _cache_path(family: str, split: str | None, key: dict) -> Path:
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return CACHE_DIR / f"{family}-{split or 'all'}-{digest}.npz"


def _dataset_identity(root: Path) -> str:
    """The sha256 of a built set's manifest (its exact files), else the folder itself: two sets
    holding the same relative file names must not share cached latents."""
    from vtbench.data.build import MANIFEST_NAME
    from vtbench.data.episode_file import sha256_file

    manifest = root / MANIFEST_NAME
    return sha256_file(manifest) if manifest.exists() else str(root.resolve())


def family_latents(
    data_root: str | Path,
    family: str,
    split: str | None,
    vae,
    visual_ae,
    encoders_key: dict,
    limit: int | None = None,
) -> list[EpisodeLatents]:
    """Every episode of ``split`` (None: all) of one family's set, encoded (read from the cache
    if there)."""
    root = Path(data_root) / family
    if not (root / "dataset.json").exists():
        raise FileNotFoundError(
            f"no standard {family} set under {root}; build it with: "
            f"vtbench data build --families {family}"
        )
    files = dataset_files(root, split)[:limit]
    key = {
        **encoders_key,
        "data": _dataset_identity(root),
        "files": [p.relative_to(root).as_posix() for p in files],
    }
    cache = _cache_path(family, split, key)
    if cache.exists():
        return _read_cache(cache, family)
    episodes = [
        encode_episode(p, family, vae, visual_ae, p.relative_to(root).as_posix()) for p in files
    ]
    _write_cache(cache, episodes)
    return episodes


ARRAYS = ("tactile", "visual", "dyn", "amp", "proprio")


def _write_cache(path: Path, episodes: list[EpisodeLatents]) -> None:
    from vtbench.atomic import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {a: np.concatenate([getattr(e, a) for e in episodes]) for a in ARRAYS}
    meta = [{"name": e.name, "embodiment": e.embodiment, "steps": e.steps} for e in episodes]
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **arrays)


def _read_cache(path: Path, family: str) -> list[EpisodeLatents]:
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        arrays = {a: z[a] for a in ARRAYS}
    out, k = [], 0
    for m in meta:
        n = m["steps"]
        parts = {a: arrays[a][k : k + n] for a in ARRAYS[:-1]}
        proprio = arrays["proprio"][k * FRAMES_PER_STEP : (k + n) * FRAMES_PER_STEP]
        out.append(EpisodeLatents(family, m["name"], m["embodiment"], proprio=proprio, **parts))
        k += n
    return out


# -- the condition's actions ---------------------------------------------------------------------
@dataclass(frozen=True)
class WristCamera:
    """The wrist camera of an embodiment: intrinsics and its mount on the TCP."""

    intrinsics: PinholeCamera
    mount: CameraMount


def wrist_camera(embodiment: str, image_size: tuple[int, int] = (96, 96)) -> WristCamera:
    """The wrist camera's intrinsics and TCP mount of ``embodiment``: the calibration its env
    computes (``VTEnv.wrist_camera``, the one the agents are given)."""
    from vtbench.core.env import VTEnv
    from vtbench.sim.pointcloud import calibrated_camera

    env = VTEnv("probe", embodiment=embodiment, image_size=image_size, obs_mode="state")
    try:
        return WristCamera(*calibrated_camera(env.wrist_camera, *image_size))
    finally:
        env.close()


def encode_actions(proprio: np.ndarray, encoding: str, camera: WristCamera | None) -> np.ndarray:
    """The condition's end-effector history (T, 2 | 3) from the proprioception of the
    conditioning steps (T, 10), the last row being the current step: ``"2d"`` the TCP positions
    projected onto the current wrist image (pixels scaled to [-1, 1]), ``"3d_abs"`` the positions
    in the world (m), ``"3d_rel"`` the positions minus the current one (m)."""
    pos = proprio[:, :3].astype(np.float64)
    if encoding == "3d_abs":
        return pos.astype(np.float32)
    if encoding == "3d_rel":
        return (pos - pos[-1]).astype(np.float32)
    if camera is None:
        raise ValueError("the 2d action encoding needs the wrist camera")
    rot = rotation_from_columns(proprio[-1, 3:6], proprio[-1, 6:9])
    cam_pos, cam_rot = camera.mount.pose(pos[-1], rot)
    px, _ = camera.intrinsics.project(pos, cam_pos, cam_rot)
    size = np.array([camera.intrinsics.width, camera.intrinsics.height], np.float64)
    return (px / size * 2.0 - 1.0).astype(np.float32)


class LatentWindows(Dataset):
    """Windows of ``history + horizon`` latent steps every ``stride`` steps of each episode;
    ``ds[i]`` is a dict of float32 tensors: ``tactile``, ``visual``, ``dyn``, ``amp`` (the window's
    steps) and ``action`` (``history * 4`` end-effector positions, :func:`encode_actions`)."""

    def __init__(
        self,
        episodes: list[EpisodeLatents],
        history: int,
        horizon: int,
        stride: int,
        encoding: str,
        cameras: dict[str, WristCamera] | None = None,
    ):
        self.episodes = list(episodes)
        self.history, self.horizon = int(history), int(horizon)
        self.encoding, self.cameras = encoding, dict(cameras or {})
        span = self.history + self.horizon
        self.index = [
            (i, s)
            for i, e in enumerate(self.episodes)
            for s in range(0, e.steps - span + 1, max(1, int(stride)))
        ]
        if not self.index:
            raise ValueError(f"no episode is {span} latent steps long")

    def __len__(self) -> int:
        return len(self.index)

    def window(self, idx: int) -> tuple[EpisodeLatents, int]:
        return self.episodes[self.index[idx][0]], self.index[idx][1]

    def __getitem__(self, idx: int) -> dict[str, torch.Tensor]:
        ep, s = self.window(idx)
        span = slice(s, s + self.history + self.horizon)
        c = (s + self.history) * FRAMES_PER_STEP
        proprio = ep.proprio[s * FRAMES_PER_STEP : c]
        action = encode_actions(proprio, self.encoding, self.cameras.get(ep.embodiment))
        out = {a: torch.from_numpy(getattr(ep, a)[span].astype(np.float32)) for a in ARRAYS[:4]}
        out["action"] = torch.from_numpy(action)
        return out

    def families(self) -> np.ndarray:
        return np.array([self.episodes[i].family for i, _ in self.index])

    def summary(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for f in self.families():
            out[str(f)] = out.get(str(f), 0) + 1
        return dict(sorted(out.items()))
