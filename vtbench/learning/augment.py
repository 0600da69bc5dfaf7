"""Random-crop augmentation of image observations (Diffusion Policy: 84 x 84 crops of 96 x 96).

Training sees a random crop per sample, the same crop for every frame of that sample's
observation window (the frames are one camera looking at one scene, so they shift together);
inference sees the centre crop, so train and test images have the same size and scale.
"""

from __future__ import annotations

import torch


def crop_size(image_size: int, fraction: float) -> int:
    """The crop side for ``fraction`` of ``image_size`` (at least 1 pixel, at most the image)."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"crop fraction={fraction!r} must lie in (0, 1]")
    return max(1, min(image_size, round(image_size * fraction)))


def random_crop(
    images: torch.Tensor, size: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """(B, ..., C, H, W) -> (B, ..., C, size, size), one random offset per batch entry."""
    h, w = images.shape[-2:]
    if size > min(h, w):
        raise ValueError(f"crop size {size} exceeds the image size {h} x {w}")
    b = images.shape[0]
    top = torch.randint(0, h - size + 1, (b,), generator=generator).tolist()
    left = torch.randint(0, w - size + 1, (b,), generator=generator).tolist()
    return torch.stack(
        [img[..., t : t + size, s : s + size] for img, t, s in zip(images, top, left, strict=True)]
    )


def center_crop(images: torch.Tensor, size: int) -> torch.Tensor:
    """(..., H, W) -> (..., size, size) around the centre (the inference-time crop)."""
    h, w = images.shape[-2:]
    if size > min(h, w):
        raise ValueError(f"crop size {size} exceeds the image size {h} x {w}")
    t, s = (h - size) // 2, (w - size) // 2
    return images[..., t : t + size, s : s + size]
