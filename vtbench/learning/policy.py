"""A diffusion policy over multi-rate observation windows: encoders per modality + the 1-D U-Net.

This is the model every chunk-predicting agent shares (DP, DP+tactile, and the slow policy of
the later methods): an :class:`ObservationEncoder` turns one training window or one runtime
window (2 camera frames, the 8 tactile frames of that window, 2 proprio samples) into one flat
condition vector, and :class:`DiffusionPolicy` denoises a chunk of 6 normalised actions
conditioned on it (DDPM loss in training, DDIM sampling at run time). Which modalities a policy
sees is configuration (:class:`ObservationConfig`), so DP and DP+tactile are the same class.

Inputs, as :class:`vtbench.data.torch_dataset.WindowDataset` yields them and
:func:`window_to_batch` builds them from a runtime window with the same statistics:

* ``rgb_wrist``: (B, 2, 3, H, W) floats in [0, 1]; the encoder sees a random crop of side
  ``crop_size(H, image.crop)`` in training (one offset per sample, shared by its frames) and the
  centre crop at run time;
* ``tactile_left`` / ``tactile_right``: (B, 8, rows, cols, 3), standardised per channel; encoded
  frame by frame by a per-pad PCA (fitted once on the training set, RDP's 15 components) or a
  small learned conv;
* ``proprio``: (B, 2, 10), min-max normalised; a shared MLP per sample;
* ``object_state`` (state-oracle policies, ``ObservationConfig.object_state``): (B, 2, k), the
  task's observable object state (``Task.observable_fields`` of the privileged vector) at the
  proprio samples, min-max normalised; its own MLP per sample;
* ``action``: (B, 6, 7) min-max normalised chunk and its padding mask (training only).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from vtbench.data.torch_dataset import OBJECT_STATE_KEY
from vtbench.learning.augment import center_crop, crop_size, random_crop
from vtbench.learning.config import (
    DiffusionConfig,
    ImageEncoderConfig,
    MLPConfig,
    PCAConfig,
    PointNetConfig,
    TactileConvConfig,
    UNetConfig,
)
from vtbench.learning.diffusion import NoiseSchedule, ddim_sample, ddpm_loss
from vtbench.learning.encoders import (
    MarkerConvEncoder,
    PCAEncoder,
    PointNetEncoder,
    ProprioMLP,
    ResNetEncoder,
    encode_frames,
)
from vtbench.learning.unet import ConditionalUnet1D
from vtbench.sim.pointcloud import PointCloudConfig

TACTILE_ENCODERS = ("pca", "conv")
PCA_FIT_FRAMES = 30_000  # RDP fitted its PCA on about 28k frames


@dataclass(frozen=True)
class ObservationConfig:
    """Which observation keys a policy sees, and how many frames of each (the paper's window)."""

    visual_keys: tuple[str, ...] = ("rgb_wrist",)
    tactile_keys: tuple[str, ...] = ()
    proprio_key: str = "proprio"
    tactile_encoder: str = "pca"  # "pca" (fitted, RDP) or "conv" (learned)
    visual_frames: int = 2
    tactile_frames: int = 8
    proprio_samples: int = 2
    # Read the task's observable object state (from the privileged vector) as an input: the
    # state-oracle rungs, which replace the image by what a perfect camera would measure.
    object_state: bool = False
    # Training only: weight of an auxiliary loss that regresses the observable object state of
    # each camera frame from that frame's image features (a linear head). The state is read
    # from the recorded privileged stream in training; at run time the policy sees the images
    # alone, so it asks the env for nothing more than a camera policy does.
    object_state_aux: float = 0.0
    # Training only: the probability that a sample's whole tactile window is replaced by the
    # features' training mean (history dropout against a shortcut through the tactile history).
    tactile_dropout: float = 0.0
    # Width of a learned bottleneck (an MLP, ``tactile_window`` config) over the whole tactile
    # window's features before they join the condition; 0: the raw features join it.
    tactile_bottleneck: int = 0
    # Clip min-max inputs to the training range (the core's behaviour before observations were
    # mapped linearly); checkpoints that predate this field load with True.
    clip_observations: bool = False
    # A point cloud of the wrist depth camera per visual frame, (frames, N, 3) in the TCP frame,
    # encoded by a PointNet ("point_cloud"; vtbench.sim.pointcloud builds it); "" for none.
    point_cloud_key: str = ""
    # Learn the gripper command as its offset from the finger width measured at the plan
    # (vtbench.data.torch_dataset.Normalizer says why); checkpoints that predate this field
    # load with False.
    relative_gripper: bool = False

    @property
    def reads_object_state(self) -> bool:
        """Whether training windows carry the object state (as an input or as a target)."""
        return self.object_state or self.object_state_aux > 0

    @property
    def keys(self) -> tuple[str, ...]:
        """The observation keys the runtime must provide."""
        state = ("privileged",) if self.object_state else ()
        depth = ("depth_wrist",) if self.point_cloud_key else ()  # the cloud is built from it
        return (*self.visual_keys, *depth, *self.tactile_keys, self.proprio_key, *state)


@dataclass(frozen=True)
class DiffusionPolicyConfig:
    """Everything that defines the network (saved in the checkpoint, rebuilt from it)."""

    observation: ObservationConfig = ObservationConfig()
    image: ImageEncoderConfig = ImageEncoderConfig()
    pca: PCAConfig = PCAConfig()
    tactile_conv: TactileConvConfig = TactileConvConfig()
    proprio: MLPConfig = MLPConfig()
    object_state: MLPConfig = MLPConfig()
    tactile_window: MLPConfig = MLPConfig()  # hidden widths of the bottleneck MLP
    pointnet: PointNetConfig = PointNetConfig()
    cloud: PointCloudConfig = PointCloudConfig()  # how the point clouds are built (if read)
    unet: UNetConfig = UNetConfig()
    diffusion: DiffusionConfig = DiffusionConfig()
    action_dim: int = 7
    chunk: int = 6  # actions per plan, at the 15 Hz visual rate


@dataclass(frozen=True)
class ObservationShapes:
    """The per-frame shapes of the data a policy was built for (stored in the checkpoint)."""

    image_size: int = 96  # camera image side (square), before cropping
    tactile: tuple[int, ...] = (35, 20, 3)  # one pad's marker lattice (rows, cols, 3)
    proprio_dim: int = 10
    # The privileged fields read as the object state, and their flat indices in the training
    # data's privileged vector (the runtime checks the task's layout gives the same ones).
    object_state_fields: tuple[str, ...] = ()
    object_state_columns: tuple[int, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)


class ObservationEncoder(nn.Module):
    """A window (dict of batched tensors) -> one condition vector (B, out_dim)."""

    def __init__(self, config: DiffusionPolicyConfig, shapes: ObservationShapes):
        super().__init__()
        obs = config.observation
        if obs.tactile_encoder not in TACTILE_ENCODERS:
            from vtbench.core.errors import unknown_name

            raise unknown_name("tactile encoder", obs.tactile_encoder, TACTILE_ENCODERS)
        if obs.tactile_dropout and obs.tactile_encoder != "pca":
            raise ValueError("tactile_dropout needs features of known training mean (pca)")
        self.obs = obs
        # Run-time diagnostic: feed the tactile features' training mean instead of the observed
        # window ("uses the input" against "is misled by it"); see hold_tactile_at_mean.
        self.hold_tactile = False
        self.crop = crop_size(shapes.image_size, config.image.crop)
        self.images = nn.ModuleDict({k: ResNetEncoder(config.image) for k in obs.visual_keys})
        tactile_dim = int(np.prod(shapes.tactile))
        self.tactile = nn.ModuleDict(
            {
                k: PCAEncoder(tactile_dim, config.pca)
                if obs.tactile_encoder == "pca"
                else MarkerConvEncoder(config.tactile_conv)
                for k in obs.tactile_keys
            }
        )
        self.proprio = ProprioMLP(shapes.proprio_dim, config.proprio)
        self.points = PointNetEncoder(config.pointnet) if obs.point_cloud_key else None
        window_dim = obs.tactile_frames * sum(e.out_dim for e in self.tactile.values())
        self.tactile_window = None
        if obs.tactile_bottleneck and self.tactile:
            mlp = dataclasses.replace(config.tactile_window, out_dim=obs.tactile_bottleneck)
            self.tactile_window = ProprioMLP(window_dim, mlp)
            window_dim = obs.tactile_bottleneck
        self.state = None
        if obs.reads_object_state and not shapes.object_state_columns:
            raise ValueError(
                "a policy that reads the object state needs its columns "
                "(ObservationShapes.object_state_columns; the task's observable_fields)"
            )
        if obs.object_state:
            self.state = ProprioMLP(len(shapes.object_state_columns), config.object_state)
        if obs.object_state_aux > 0 and not self.images:
            raise ValueError("object_state_aux regresses the object state from images: no camera")
        self.state_heads = nn.ModuleDict(
            {
                k: nn.Linear(e.out_dim, len(shapes.object_state_columns))
                for k, e in self.images.items()
                if obs.object_state_aux > 0
            }
        )
        state_dim = self.state.out_dim if self.state is not None else 0
        points_dim = self.points.out_dim if self.points is not None else 0
        self.out_dim = (
            obs.visual_frames * (sum(e.out_dim for e in self.images.values()) + points_dim)
            + window_dim
            + obs.proprio_samples * (self.proprio.out_dim + state_dim)
        )

    def fit(self, tactile_frames: dict[str, np.ndarray]) -> None:
        """Fits the PCA tactile encoders on (N, rows, cols, 3) standardised training frames."""
        for key, enc in self.tactile.items():
            if isinstance(enc, PCAEncoder):
                enc.fit(tactile_frames[key])

    def forward(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Random crops when ``self.training`` (seeded by ``generator``), centre crops otherwise."""
        return self.encode(batch, generator)[0]

    def encode(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The condition vector, and every camera's per-frame features (B, frames, out_dim)."""
        images = self.image_features(batch, generator)
        feats = [f.flatten(1) for f in images.values()]
        if self.points is not None:
            feats.append(encode_frames(self.points, batch[self.obs.point_cloud_key], 2))
        if self.tactile:
            feats.append(self._tactile_features(batch, generator))
        feats.append(encode_frames(self.proprio, batch[self.obs.proprio_key], 1))
        if self.state is not None:
            feats.append(encode_frames(self.state, batch[OBJECT_STATE_KEY], 1))
        return torch.cat(feats, dim=-1), images

    def image_features(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """Every camera's per-frame features (B, frames, out_dim): random crops in training
        (seeded by ``generator``), the centre crop otherwise."""
        images = {}
        for key, enc in self.images.items():
            x = batch[key]
            x = random_crop(x, self.crop, generator) if self.training else center_crop(x, self.crop)
            images[key] = encode_frames(enc, x, 3).reshape(*x.shape[:2], -1)
        return images

    def object_state_loss(
        self, images: dict[str, torch.Tensor], state: torch.Tensor
    ) -> torch.Tensor:
        """Mean squared error of every camera's per-frame object-state regression; ``state`` is
        the normalised object state at the camera frames (B, frames, k)."""
        errors = [((head(images[k]) - state) ** 2).mean() for k, head in self.state_heads.items()]
        return torch.stack(errors).mean()

    def _tactile_features(self, batch, generator) -> torch.Tensor:
        """Every pad's frames encoded, (B, frames * pads * out_dim), through the bottleneck when
        there is one. A PCA feature's training mean is 0 (it is centred on the training frames),
        which is what a held or dropped window becomes."""
        f = torch.cat([encode_frames(e, batch[k], 3) for k, e in self.tactile.items()], dim=-1)
        if self.hold_tactile:
            f = torch.zeros_like(f)
        elif self.training and self.obs.tactile_dropout > 0:
            f = f * (torch.rand(f.shape[0], 1, generator=generator) >= self.obs.tactile_dropout)
        return f if self.tactile_window is None else self.tactile_window(f)

    def hold_tactile_at_mean(self, hold: bool = True) -> None:
        """Whether the tactile features are held at their training mean (PCA encoders only)."""
        if hold and any(not isinstance(e, PCAEncoder) for e in self.tactile.values()):
            raise ValueError("holding the tactile features at their mean needs PCA encoders")
        self.hold_tactile = bool(hold)


class DiffusionPolicy(nn.Module):
    """Observation encoder + conditional U-Net: DDPM loss in training, DDIM chunks at run time."""

    config_class = DiffusionPolicyConfig

    def __init__(
        self, config: DiffusionPolicyConfig, shapes: ObservationShapes, encoder: nn.Module = None
    ):
        """``encoder``: another observation encoder (with ``encode(batch, generator)`` returning
        the condition and the per-frame image features, ``fit`` and ``out_dim``; OmniVTA's
        fusion of predicted touch and vision) in place of :class:`ObservationEncoder`."""
        super().__init__()
        self.config, self.shapes = config, shapes
        self.encoder = encoder if encoder is not None else ObservationEncoder(config, shapes)
        self.unet = ConditionalUnet1D(config.action_dim, self.encoder.out_dim, config.unet)
        self.schedule = NoiseSchedule(config.diffusion)

    def fit(self, tactile_frames: dict[str, np.ndarray]) -> None:
        self.encoder.fit(tactile_frames)

    def loss(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator
    ) -> torch.Tensor | dict[str, torch.Tensor]:
        """The DDPM loss; with ``object_state_aux``, a dict of it, the auxiliary regression
        (``object_state``) and their weighted sum (``loss``, the one minimised)."""
        cond, images = self.encoder.encode(batch, generator)
        mask = ~batch["action_is_pad"] if "action_is_pad" in batch else None
        diffusion = ddpm_loss(self.unet, self.schedule, batch["action"], cond, mask, generator)
        if not self.encoder.state_heads:
            return diffusion
        aux = self.encoder.object_state_loss(images, batch[OBJECT_STATE_KEY])
        weight = self.config.observation.object_state_aux
        return {"loss": diffusion + weight * aux, "diffusion": diffusion, "object_state": aux}

    @staticmethod
    def window_kwargs(
        config: DiffusionPolicyConfig, state_columns=None, action_key: str = "action"
    ) -> dict[str, Any]:
        """The :class:`WindowDataset` arguments of this policy's training windows."""
        obs = config.observation
        return dict(
            visual_keys=obs.visual_keys,
            tactile_keys=obs.tactile_keys,
            proprio_key=obs.proprio_key,
            visual_frames=obs.visual_frames,
            tactile_frames=obs.tactile_frames,
            proprio_samples=obs.proprio_samples,
            action_chunk=config.chunk,
            state_columns=state_columns,
            action_key=action_key,
            point_cloud=config.cloud if obs.point_cloud_key else None,
            point_cloud_key=obs.point_cloud_key or "point_cloud",
            relative_gripper=obs.relative_gripper,
        )

    @torch.no_grad()
    def sample(
        self,
        batch: dict[str, torch.Tensor],
        generator: torch.Generator | None = None,
        steps: int | None = None,
    ) -> torch.Tensor:
        """Normalised action chunks (B, chunk, action_dim) for a batch of windows."""
        cond = self.encoder(batch)
        b = cond.shape[0]
        shape = (b, self.config.chunk, self.config.action_dim)
        return ddim_sample(self.unet, self.schedule, shape, cond, steps, generator)


def planning_width(window: dict[str, np.ndarray], obs: ObservationConfig) -> float:
    """The finger width measured at the plan (the newest proprio sample of a runtime window):
    what a relative gripper command is added to (``Normalizer.unnormalize_action``)."""
    from vtbench.data.torch_dataset import GRIPPER_PROPRIO

    return float(np.asarray(window[obs.proprio_key])[-1, GRIPPER_PROPRIO])


def window_to_batch(
    window: dict[str, np.ndarray],
    obs: ObservationConfig,
    normalizer,
    state_columns: tuple[int, ...] = (),
) -> dict:
    """A runtime window (``ObservationHistory.window()``) -> a batch of one, as training saw it.

    Camera frames (T, H, W, 3) uint8 -> (1, T, 3, H, W) in [0, 1]; tactile fields standardised;
    proprio (and the object state, ``state_columns`` of the privileged vector) min-max
    normalised: the transforms of ``WindowDataset.__getitem__``, with the same
    :class:`vtbench.data.torch_dataset.Normalizer`.
    """
    out = {}
    for key in obs.visual_keys:
        img = np.asarray(window[key])
        x = img.transpose(0, 3, 1, 2).astype(np.float32) / 255.0
        out[key] = torch.from_numpy(np.ascontiguousarray(x))[None]
    for key in obs.tactile_keys:
        x = normalizer.standardize(key, np.asarray(window[key], np.float32))
        out[key] = torch.from_numpy(np.ascontiguousarray(x))[None]
    p = normalizer.minmax("proprio", np.asarray(window[obs.proprio_key], np.float32))
    out[obs.proprio_key] = torch.from_numpy(np.ascontiguousarray(p))[None]
    if obs.point_cloud_key:  # built by the agent from the depth frames, already in metres
        x = np.asarray(window[obs.point_cloud_key], np.float32)
        out[obs.point_cloud_key] = torch.from_numpy(np.ascontiguousarray(x))[None]
    if obs.object_state:
        x = np.asarray(window["privileged"], np.float32)[:, list(state_columns)]
        x = normalizer.minmax("privileged", x, state_columns)
        out[OBJECT_STATE_KEY] = torch.from_numpy(np.ascontiguousarray(x))[None]
    return out
