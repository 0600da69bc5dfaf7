"""The adaptive fusion policy's touch: TactileVAE latents and the world model's prediction.

A plan at control step ``t`` (a multiple of the camera period, 4 at 15 Hz camera / 60 Hz control,
as for every chunked agent) reads, for both pads:

* **the current latent** (``tactile_latent``): the TactileVAE's latent map of frames t-3 .. t;
* **the predicted latents** (``predicted_latents``): the predictor's next ``prediction_steps``
  latent steps, conditioned as the world model was trained: the latents of frames t-7 .. t-4 and
  t-3 .. t, the visual autoencoder's maps of the wrist frames at t-4 and t (the window's two
  camera frames) and the TCP positions of steps t-7 .. t projected onto the current wrist image
  (``omnivta.world_model.data.encode_actions``);
* in training only, **the contact label** (``contact``): whether the env's interaction contact
  (``info["contact"]``, recorded per step) holds at any step t+1 .. t+4K of the predicted window.
  The paper thresholds the deformation; here the pads feel a held tool from the first step in
  wipe, peel, cut and assembly (the field is never at rest there), so the label is the recorded
  interaction contact, which is tool-on-workpiece contact for a held tool and a pad's normal
  force above 1e-4 N otherwise. In adjust the object is held throughout and the label is always 1.

Latents enter standardised by the world model's per-channel tactile scale, and are rounded to
float16 in training and at run time alike (the training cache stores float16), so a recorded
step gives the policy the same input in both.

**Causality and exactness.** The encoder is causal with a receptive field of 14 frames before
a latent step's first frame, so the latent of frames t-3 .. t depends on frames t-17 .. t only.
Training encodes each episode once (:func:`episode_touch`), shifted so that latent steps end at
the anchors and with step 0's frames repeated in front (the runtime's padding before the episode
start); at run time (:class:`TouchState`) the newest :data:`ENCODE_FRAMES` frames are encoded and
the previous plan's latent is reused for frames t-7 .. t-4. Both give the latent of the same
frames with the same context, equal to float rounding (tested).
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset
from vtbench.omnivta.policy.configuration import TouchConfig
from vtbench.omnivta.world_model.data import (
    FRAMES_PER_STEP,
    IMAGE_KEY,
    WristCamera,
    encode_actions,
    wrist_camera,
)

from vtbench.data.tactile_clips import PAD_KEYS

CURRENT_LATENT = "tactile_latent"  # (B, pads, C, h, w): the newest latent step
PREDICTED_LATENTS = "predicted_latents"  # (B, K, pads, C, h, w): the predictor's future steps
CONTACT = "contact"  # (B,): interaction contact within the predicted window (training label)

ENCODE_FRAMES = 20  # the newest frames encoded per plan: the 4 of the latent step + its context
HISTORY_STEPS = 2  # the conditioning latent steps of the world model
CONDITION_STEPS = HISTORY_STEPS * FRAMES_PER_STEP  # the TCP positions of its action condition
WINDOW_FRAMES = ENCODE_FRAMES + FRAMES_PER_STEP  # tactile frames an agent keeps
CACHE_DIR = Path("runs/cache/afp")
TOUCH_STREAMS = (*PAD_KEYS, IMAGE_KEY, "proprio", "contact")  # what episode_touch reads


@functools.lru_cache(maxsize=8)
def camera_of(embodiment: str) -> WristCamera:
    """The wrist camera the world model's action condition projects onto (its 96 x 96 frame)."""
    return wrist_camera(embodiment)


def noise_seed(episode_seed: int, step: int) -> int:
    """The seed of the predictor's DDIM noise for the plan at ``step`` of an episode."""
    return (int(episode_seed) * 1_000_003 + int(step)) % (2**63)


class TouchModels:
    """The frozen TactileVAE, visual autoencoder and predictor the AFP's touch comes from,
    loaded by name (their committed checkpoints) with the checkpoints' sha256."""

    def __init__(self, config: TouchConfig = TouchConfig()):
        from vtbench.data.episode_file import sha256_file
        from vtbench.learning.components import get_component, load_component

        if not 1 <= config.prediction_steps <= 6:
            raise ValueError(f"prediction_steps={config.prediction_steps}: 1..6 latent steps")
        self.config = config
        names = {"tactile_vae": "tactile_vae", "visual_ae": "visual_ae"}
        names["predictor"] = config.predictor
        self.vae = load_component("tactile_vae")
        self.visual = load_component("visual_ae")
        self.predictor = load_component(config.predictor)
        self.checkpoints = {
            role: sha256_file(get_component(name).checkpoint) for role, name in names.items()
        }
        self.scale = self.predictor.tactile_scale[:, None, None]  # (C, 1, 1)
        self.prediction_steps = int(config.prediction_steps)

    def standardise(self, z: torch.Tensor) -> np.ndarray:
        """Latents (..., C, h, w) -> standardised float16 (the policy's input precision)."""
        return (z / self.scale).numpy().astype(np.float16)

    @torch.no_grad()
    def encode_tactile(self, frames: np.ndarray) -> torch.Tensor:
        """Raw fields (pads, T, rows, cols, 3) mm -> latent means (pads, T / 4, C, h, w)."""
        return self.vae.encode(torch.from_numpy(np.asarray(frames, np.float32)))[0]

    @torch.no_grad()
    def encode_images(self, images: np.ndarray) -> torch.Tensor:
        """Wrist frames (N, H, W, 3) uint8 -> visual latent means (N, C_v, h_v, w_v)."""
        return self.visual.encode(torch.from_numpy(np.ascontiguousarray(images)))[0]

    @torch.no_grad()
    def predict(self, tactile, visual, actions, seeds) -> torch.Tensor:
        """The predicted latents (B, prediction_steps, pads, C, h, w) from the conditioning
        steps' tactile (B, 2, pads, C, h, w) and visual (B, 2, C_v, h_v, w_v) latents, the
        action condition (B, 8, 2) and one noise seed per sample."""
        wm = self.predictor
        noise = torch.stack(
            [torch.randn(wm.noise_shape, generator=torch.Generator().manual_seed(s)) for s in seeds]
        )
        batch = {"tactile": tactile, "visual": visual, "action": torch.as_tensor(actions)}
        out = wm.predict(batch, steps=self.config.ddim_steps, noise=noise)
        return out[:, : self.prediction_steps]


def episode_touch(ep, models: TouchModels, anchors: np.ndarray) -> dict[str, np.ndarray]:
    """The AFP's touch at each anchor step (multiples of 4) of a recorded episode (see the
    module docstring): ``tactile_latent`` (A, pads, C, h, w) and ``predicted_latents`` (A, K,
    pads, C, h, w) float16, ``contact`` (A,) bool."""
    anchors = np.asarray(anchors, np.int64)
    if anchors.size == 0:
        raise ValueError("no anchors")
    if np.any(anchors % FRAMES_PER_STEP):
        raise ValueError(f"anchors must be multiples of {FRAMES_PER_STEP} (the camera period)")
    n = ep.n_steps
    # Steps -19 .. last anchor: latent step j ends at step 4j - 16, so anchor t is j = t/4 + 4.
    first = 1 - ENCODE_FRAMES
    steps = np.maximum(np.arange(first, int(anchors.max()) + 1), 0)
    fields = np.stack([ep.streams[p].at(steps) for p in PAD_KEYS])
    latents = models.encode_tactile(fields).transpose(0, 1)  # (K, pads, C, h, w)
    j = torch.from_numpy((anchors - first + 1) // FRAMES_PER_STEP - 1)
    current, previous = latents[j], latents[j - 1]
    image_steps = np.unique(np.concatenate([anchors, np.maximum(anchors - 4, 0)]))
    visual = models.encode_images(ep.streams[IMAGE_KEY].at(image_steps))
    at = {int(s): i for i, s in enumerate(image_steps)}
    vis = torch.stack(
        [visual[[at[max(int(t) - 4, 0)], at[int(t)]]] for t in anchors]
    )  # (A, 2, C_v, h_v, w_v)
    camera = camera_of(str(ep.attrs["embodiment"]))
    encoding = models.predictor.cfg.action_encoding
    proprio = ep.streams["proprio"]
    actions = np.stack(
        [
            encode_actions(
                proprio.at(np.maximum(np.arange(t - CONDITION_STEPS + 1, t + 1), 0)),
                encoding,
                camera,
            )
            for t in anchors
        ]
    )
    seed = int(ep.attrs["seed"])
    predicted = torch.cat(
        [
            models.predict(
                torch.stack([previous[k], current[k]], dim=1),
                vis[k],
                actions[k.numpy()],
                [noise_seed(seed, int(t)) for t in anchors[k.numpy()]],
            )
            for k in torch.arange(len(anchors)).split(128)
        ]
    )
    horizon = models.prediction_steps * FRAMES_PER_STEP
    contact = ep.streams["contact"].at(np.minimum(anchors[:, None] + np.arange(1, horizon + 1), n))
    return {
        CURRENT_LATENT: models.standardise(current),
        PREDICTED_LATENTS: models.standardise(predicted),
        CONTACT: contact.astype(bool).any(axis=1),
    }


class TouchState:
    """The run-time side of :func:`episode_touch`: one plan's touch from the agent's window
    (``WINDOW_FRAMES`` tactile frames per pad, 2 camera frames, ``CONDITION_STEPS`` proprio
    samples at the control rate), reusing the previous plan's latent and visual maps when that
    plan was 4 steps earlier."""

    def __init__(self, models: TouchModels):
        self.models = models
        self.reset(0, "")

    def reset(self, episode_seed: int, embodiment: str) -> None:
        self.seed, self.embodiment = int(episode_seed), embodiment
        self._last: tuple[int, torch.Tensor, torch.Tensor] | None = None

    def __call__(self, window: dict[str, np.ndarray], step: int) -> dict[str, np.ndarray]:
        m = self.models
        fields = np.stack([window[p] for p in PAD_KEYS])  # (pads, WINDOW_FRAMES, rows, cols, 3)
        if fields.shape[1] != WINDOW_FRAMES:
            raise ValueError(f"{fields.shape[1]} tactile frames: the AFP keeps {WINDOW_FRAMES}")
        current = m.encode_tactile(fields[:, -ENCODE_FRAMES:])[:, -1]
        images = np.asarray(window[IMAGE_KEY])
        last = self._last
        if last is not None and last[0] == step - FRAMES_PER_STEP:
            previous, vis_previous = last[1], last[2]
            vis_current = m.encode_images(images[-1:])[0]
        else:
            previous = m.encode_tactile(fields[:, :ENCODE_FRAMES])[:, -1]
            vis_previous, vis_current = m.encode_images(images)
        self._last = (step, current, vis_current)
        camera = camera_of(self.embodiment)
        actions = encode_actions(
            np.asarray(window["proprio"][-CONDITION_STEPS:]),
            m.predictor.cfg.action_encoding,
            camera,
        )
        predicted = m.predict(
            torch.stack([previous, current])[None],
            torch.stack([vis_previous, vis_current])[None],
            actions[None],
            [noise_seed(self.seed, step)],
        )[0]
        return {CURRENT_LATENT: m.standardise(current), PREDICTED_LATENTS: m.standardise(predicted)}


class AFPWindows(Dataset):
    """A :class:`vtbench.data.torch_dataset.WindowDataset` of camera and proprio windows with
    the AFP's touch of every sample (:func:`episode_touch`), computed once per set and cached
    under ``runs/cache/afp`` keyed by the set's files and the touch models' checkpoints.
    Everything else (episodes, normaliser, files) is the base dataset's."""

    def __init__(self, base, models: TouchModels, progress: bool = False):
        self.base = base
        if base.camera_every != FRAMES_PER_STEP:
            raise ValueError(
                f"{base.root}: camera every {base.camera_every} control steps; the AFP's latent "
                f"steps are {FRAMES_PER_STEP} frames, one camera period"
            )
        self.models = models
        self.touch = self._load_or_compute(models, progress)
        self._starts = np.cumsum([0] + [len(range(0, n, FRAMES_PER_STEP)) for n in base.lengths])
        self._sample = {s: k for k, s in enumerate(base.samples)}

    def row_of(self, episode: int, anchor: int) -> int:
        """The touch row of an anchor step (a multiple of 4) of episode ``episode``."""
        return int(self._starts[episode]) + anchor // FRAMES_PER_STEP

    def sample_of(self, episode: int, anchor: int) -> int:
        """The sample index of the window anchored at ``anchor`` of episode ``episode``."""
        return self._sample[(episode, anchor)]

    def _cache_path(self, models: TouchModels) -> Path:
        from vtbench.omnivta.world_model.data import _dataset_identity

        key = {
            "data": _dataset_identity(self.base.root),
            "files": [str(p.relative_to(self.base.root)) for p in self.base.files],
            "checkpoints": models.checkpoints,
            "touch": asdict(models.config),
        }
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
        return CACHE_DIR / f"{self.base.root.name}-{digest}.npz"

    def _load_or_compute(self, models: TouchModels, progress: bool) -> dict[str, np.ndarray]:
        path = self._cache_path(models)
        if path.exists():
            with np.load(path) as z:
                return {k: z[k] for k in (CURRENT_LATENT, PREDICTED_LATENTS, CONTACT)}
        from vtbench.data import episode_file

        parts = []
        files = self.base.files
        for k, file in enumerate(files):
            if progress and (k % 25 == 0 or k + 1 == len(files)):
                print(f"afp touch of {self.base.root}: episode {k + 1}/{len(files)}", flush=True)
            ep = episode_file.load_episode(file, TOUCH_STREAMS, state=False)
            parts.append(episode_touch(ep, models, np.arange(0, ep.n_steps, FRAMES_PER_STEP)))
        touch = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        from vtbench.atomic import atomic_path

        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **touch)
        return touch

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, idx: int) -> dict:
        out = self.base[idx]
        row = self.row_of(*self.base.samples[idx])
        for key in (CURRENT_LATENT, PREDICTED_LATENTS):
            out[key] = torch.from_numpy(self.touch[key][row].astype(np.float32))
        out[CONTACT] = torch.tensor(float(self.touch[CONTACT][row]))
        return out

    def __getattr__(self, name: str):
        if name == "base":  # not set yet (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.base, name)
