"""Observation encoders: images, tactile marker fields, proprioception -> flat feature vectors.

* :class:`ResNetEncoder`: ResNet-18's layout (7x7 stride-2 stem, max-pool, four stages of basic
  blocks, stride 2 between stages) with GroupNorm in place of BatchNorm, as Diffusion Policy does:
  batch statistics would be averaged into the EMA weights and differ between training batches and
  single-observation inference. The global average pool is replaced by :class:`SpatialSoftmax`,
  which keeps *where* features fire (keypoint coordinates), what a manipulation policy needs.
* :class:`PCAEncoder`: a fixed linear map, fitted once on the training set, of one pad's flattened
  marker displacements onto its leading principal components (RDP: 15 per pad).
* :class:`MarkerConvEncoder`: a small learned conv over the marker lattice (rows x cols x 3).
* :class:`ProprioMLP`: an MLP over the proprioceptive vector.

Every encoder maps a batch (B, ...) to (B, out_dim); inputs with extra leading axes (a time axis
of observation frames) are flattened into the batch by :func:`encode_frames`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from vtbench.learning.config import (
    ImageEncoderConfig,
    MLPConfig,
    PCAConfig,
    PointNetConfig,
    TactileConvConfig,
)


def group_norm(channels: int, groups: int) -> nn.GroupNorm:
    """GroupNorm with the largest group count <= ``groups`` that divides ``channels``."""
    g = max(1, min(groups, channels))
    while channels % g:
        g -= 1
    return nn.GroupNorm(g, channels)


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convs with GroupNorm, identity (or 1x1 strided) shortcut."""

    def __init__(self, c_in: int, c_out: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = group_norm(c_out, groups)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = group_norm(c_out, groups)
        self.shortcut = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride, bias=False), group_norm(c_out, groups)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.norm1(self.conv1(x)))
        return torch.relu(self.norm2(self.conv2(y)) + self.shortcut(x))


class SpatialSoftmax(nn.Module):
    """Feature map (B, C, H, W) -> keypoints (B, 2K): the softmax-weighted mean (x, y) per map.

    A 1x1 conv first maps the C channels to K keypoint maps; each map's softmax over the pixels
    is a distribution whose expected image coordinate (in [-1, 1]) is the keypoint.
    """

    def __init__(self, channels: int, keypoints: int):
        super().__init__()
        self.project = nn.Conv2d(channels, keypoints, 1)
        self.keypoints = keypoints

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        logits = self.project(x).flatten(2)  # (B, K, H*W)
        prob = torch.softmax(logits, dim=-1)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        ex = (prob * grid_x.reshape(1, 1, -1)).sum(-1)
        ey = (prob * grid_y.reshape(1, 1, -1)).sum(-1)
        return torch.stack([ex, ey], dim=-1).reshape(b, 2 * self.keypoints)


class ResNetEncoder(nn.Module):
    """Image (B, C, H, W) in [0, 1] -> features (B, out_dim); see the module docstring."""

    def __init__(self, config: ImageEncoderConfig = ImageEncoderConfig()):
        super().__init__()
        if not config.blocks or min(config.blocks) < 1:
            raise ValueError(f"blocks={config.blocks!r}: every stage needs at least one block")
        self.config = config
        w, g = config.width, config.groups
        self.stem = nn.Sequential(
            nn.Conv2d(config.in_channels, w, 7, 2, 3, bias=False),
            group_norm(w, g),
            nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),
        )
        stages, c = [], w
        for i, n in enumerate(config.blocks):
            c_out = w * 2**i
            layers = [BasicBlock(c, c_out, 1 if i == 0 else 2, g)]
            layers += [BasicBlock(c_out, c_out, 1, g) for _ in range(n - 1)]
            stages.append(nn.Sequential(*layers))
            c = c_out
        self.stages = nn.Sequential(*stages)
        self.pool = SpatialSoftmax(c, config.keypoints)
        self.out = nn.Linear(2 * config.keypoints, config.out_dim)
        self.out_dim = config.out_dim

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        # [0, 1] pixels centred on 0; the GroupNorms rescale the rest.
        return self.out(self.pool(self.stages(self.stem(image * 2.0 - 1.0))))


class PointNetEncoder(nn.Module):
    """Point cloud (B, N, 3) -> features (B, out_dim): shared MLP, max over points, linear."""

    def __init__(self, config: PointNetConfig = PointNetConfig()):
        super().__init__()
        self.config = config
        layers, c = [], 3
        for width in config.channels:
            layers += [nn.Linear(c, width), nn.ReLU()]
            c = width
        self.shared = nn.Sequential(*layers)
        self.out = nn.Linear(c, config.out_dim)
        self.out_dim = config.out_dim

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.out(self.shared(points / self.config.scale_m).max(dim=-2).values)


class PCAEncoder(nn.Module):
    """Flattened marker field (B, ...) -> its first ``components`` principal coordinates.

    Not trained by gradient: :meth:`fit` computes the mean and the principal axes from training
    samples once (numpy SVD, float64), and both are buffers, so they are saved in the state dict
    and restored with the checkpoint. Coordinates are divided by the per-component standard
    deviation so each feature has unit variance on the training set (``whiten``), or all by
    the first component's, which keeps their relative sizes.
    """

    def __init__(self, input_dim: int, config: PCAConfig = PCAConfig()):
        super().__init__()
        self.config = config
        self.input_dim = int(input_dim)
        self.out_dim = config.components
        self.register_buffer("mean", torch.zeros(self.input_dim))
        self.register_buffer("axes", torch.zeros(config.components, self.input_dim))
        self.register_buffer("scale", torch.ones(config.components))

    def fit(self, samples) -> PCAEncoder:
        """Fits on training samples, shape (N, ...) flattening to (N, input_dim)."""
        x = np.asarray(samples, np.float64).reshape(len(samples), -1)
        k = self.config.components
        if x.shape[1] != self.input_dim:
            raise ValueError(f"PCA expects {self.input_dim} features per sample, got {x.shape[1]}")
        if len(x) <= k:
            raise ValueError(f"PCA with {k} components needs more than {k} samples, got {len(x)}")
        mean = x.mean(0)
        _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
        std = s[:k] / np.sqrt(len(x) - 1)
        axes = vt[:k]
        # Deterministic signs: the largest-magnitude entry of each axis is positive.
        signs = np.sign(axes[np.arange(k), np.abs(axes).argmax(1)])
        self.mean.copy_(torch.from_numpy(mean))
        self.axes.copy_(torch.from_numpy(axes * signs[:, None]))
        scale = std if self.config.whiten else np.full(k, std[0])
        self.scale.copy_(torch.from_numpy(np.maximum(scale, 1e-6)))
        return self

    def forward(self, field: torch.Tensor) -> torch.Tensor:
        x = field.reshape(field.shape[0], -1)
        return (x - self.mean) @ self.axes.T / self.scale


class MarkerConvEncoder(nn.Module):
    """Marker field (B, rows, cols, 3) -> (B, out_dim): stride-2 convs, global mean, linear."""

    def __init__(self, config: TactileConvConfig = TactileConvConfig()):
        super().__init__()
        self.config = config
        layers, c = [], config.in_channels
        for c_out in config.channels:
            layers += [nn.Conv2d(c, c_out, 3, 2, 1), group_norm(c_out, config.groups), nn.Mish()]
            c = c_out
        self.convs = nn.Sequential(*layers)
        self.out = nn.Linear(c, config.out_dim)
        self.out_dim = config.out_dim

    def forward(self, field: torch.Tensor) -> torch.Tensor:
        x = self.convs(field.permute(0, 3, 1, 2))  # channels-last marker lattice -> NCHW
        return self.out(x.mean(dim=(2, 3)))


class ProprioMLP(nn.Module):
    """Proprioception (B, dim) -> (B, out_dim)."""

    def __init__(self, input_dim: int, config: MLPConfig = MLPConfig()):
        super().__init__()
        self.config = config
        layers, d = [], int(input_dim)
        for h in config.hidden:
            layers += [nn.Linear(d, h), nn.Mish()]
            d = h
        layers.append(nn.Linear(d, config.out_dim))
        self.net = nn.Sequential(*layers)
        self.out_dim = config.out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def encode_frames(encoder: nn.Module, x: torch.Tensor, frame_dims: int) -> torch.Tensor:
    """Encodes (B, T, *frame) with a per-frame encoder -> (B, T * out_dim), frames in order.

    ``frame_dims`` is the number of trailing axes of one frame (3 for an image or a marker field,
    1 for a proprio vector); the leading axes are flattened into the batch and back.
    """
    feats = encoder(x.reshape(-1, *x.shape[x.ndim - frame_dims :]))
    return feats.reshape(x.shape[0], -1)
