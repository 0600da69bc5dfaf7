"""Typed, frozen configs of the learning core, with their defaults in code.

Every model piece is built from one of these dataclasses, and a checkpoint stores them as JSON
(:func:`config_to_dict`) beside the weights, so a checkpoint rebuilds exactly the network that
wrote it (:func:`config_from_dict`). The defaults are sized for one CPU thread (see
``vtbench/learning/README.md`` for the measured costs); the papers' reference settings are noted
per field.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from typing import Any, TypeVar

from vtbench.core.errors import unknown_name

T = TypeVar("T")


@dataclass(frozen=True)
class ImageEncoderConfig:
    """ResNet-18-style encoder: GroupNorm instead of BatchNorm, spatial-softmax keypoints.

    ResNet-18 is ``width=64, blocks=(2, 2, 2, 2)`` (11.2M parameters). ``width=16`` keeps the
    same depth at about 1/16 of the parameters, which one CPU thread affords at 64 x 64.
    """

    in_channels: int = 3
    width: int = 16  # channels of the stem and the first stage; each later stage doubles them
    blocks: tuple[int, ...] = (2, 2, 2, 2)  # basic blocks per stage (ResNet-18: 2, 2, 2, 2)
    groups: int = 8  # GroupNorm groups (EMA and BatchNorm statistics do not mix)
    keypoints: int = 32  # spatial-softmax keypoints (Diffusion Policy: 32)
    out_dim: int = 64  # linear projection of the 2 * keypoints coordinates
    image_size: int = 64  # square camera image side; the encoder sees a crop of `crop` of it
    crop: float = 0.875  # random-crop side as a fraction of the image (DP: 84 of 96)


@dataclass(frozen=True)
class TactileConvConfig:
    """A small conv over one pad's marker lattice (rows x cols x 3 displacements)."""

    in_channels: int = 3
    channels: tuple[int, ...] = (16, 32)  # one stride-2 conv + GroupNorm + Mish per entry
    groups: int = 8
    out_dim: int = 32


@dataclass(frozen=True)
class PCAConfig:
    """Linear tactile features: PCA of one pad's flattened marker field (RDP: 15 components)."""

    components: int = 15
    # Divide each component by its own training std (unit variance each), or all of them by the
    # first one's, which keeps the spectrum: minor components, which hold mostly the markers'
    # tracking noise when the pads are free, then stay small.
    whiten: bool = True


@dataclass(frozen=True)
class PointNetConfig:
    """PointNet over one point cloud (N, 3): a shared per-point MLP, a max-pool over the points
    (order-invariant), a linear output. Points are divided by ``scale_m`` first (a wrist cloud's
    coordinates are a few centimetres)."""

    channels: tuple[int, ...] = (64, 128, 256)
    out_dim: int = 64
    scale_m: float = 0.1


@dataclass(frozen=True)
class MLPConfig:
    """The proprioception MLP (Linear -> Mish per hidden width, then a linear output)."""

    hidden: tuple[int, ...] = (64,)
    out_dim: int = 32


@dataclass(frozen=True)
class UNetConfig:
    """Diffusion Policy's ConditionalUnet1D (reference: down_dims 256, 512, 1024, kernel 5)."""

    down_dims: tuple[int, ...] = (32, 64, 128)
    kernel_size: int = 5
    groups: int = 8
    step_embed_dim: int = 64  # sinusoidal diffusion-step embedding (reference: 256)


@dataclass(frozen=True)
class DiffusionConfig:
    """DDPM training / DDIM inference (Diffusion Policy: 100 steps, squared cosine, epsilon)."""

    train_steps: int = 100
    schedule: str = "squared_cosine"
    prediction: str = "epsilon"
    inference_steps: int = 10  # DDIM steps (reference 16, RDP 8, HybridIL 10)
    clip_sample: float = 1.0  # predicted clean samples are clipped to [-c, c]; 0 disables
    eta: float = 0.0  # DDIM stochasticity (0: deterministic given the initial noise)


@dataclass(frozen=True)
class EMAConfig:
    """Power-law EMA warm-up of Diffusion Policy: decay = 1 - (1 + step / inv_gamma)^-power."""

    power: float = 0.75
    inv_gamma: float = 1.0
    min_decay: float = 0.0
    max_decay: float = 0.9999
    update_after_step: int = 0


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with linear warm-up then cosine decay (Diffusion Policy's settings)."""

    lr: float = 1e-4
    betas: tuple[float, float] = (0.95, 0.999)
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    total_steps: int = 10_000
    min_lr_ratio: float = 0.0  # the cosine ends at lr * min_lr_ratio


def config_to_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as JSON-able nested dicts (tuples become lists)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"expected a config dataclass instance, got {type(config).__name__}")
    return dataclasses.asdict(config)


def _coerce(tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return config_from_dict(tp, value)
    if origin is tuple and isinstance(value, list | tuple):
        return tuple(value)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            if arg is not type(None) and value is not None:
                return _coerce(arg, value)
    return value


def config_from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Rebuilds ``cls`` from :func:`config_to_dict` output; unknown keys are an error."""
    if not isinstance(data, dict):
        raise TypeError(f"{cls.__name__}: expected a dict, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise unknown_name(f"{cls.__name__} field", key, names)
    return cls(**{k: _coerce(hints[k], v) for k, v in data.items()})


def with_overrides(config: T, prefix: str, overrides: dict[str, Any] | None) -> T:
    """``config`` with the ``<prefix>.a.b`` entries of ``overrides`` set: ablations from the
    command line (``vtbench train --set train.optim.lr=1e-4``); an unknown field is named."""
    mine = {
        k[len(prefix) + 1 :]: v for k, v in (overrides or {}).items() if k.startswith(prefix + ".")
    }
    if not mine:
        return config
    data = config_to_dict(config)
    for path, value in mine.items():
        *sections, leaf = path.split(".")
        target = data
        for part in sections:
            if not isinstance(target.get(part), dict):
                raise ValueError(f"{prefix}.{path}: {part!r} is not a config section")
            target = target[part]
        if leaf not in target:
            raise ValueError(f"{prefix}.{path}: no field {leaf!r} (fields: {', '.join(target)})")
        target[leaf] = value
    return config_from_dict(type(config), data)
