"""Parameters and one-thread CPU cost of the learning core's default sizes.

``python -m vtbench.learning.bench`` builds the default image encoder, proprio MLP and U-Net and
reports, at batch 1 on one thread: parameters, ms per image-encoder forward (one 2-frame
observation window), ms per U-Net denoising step, and ms per DDIM plan (encode the window, then
``--ddim-steps`` denoising steps of a ``--horizon``-action chunk). Medians over ``--repeats`` runs
after a warm-up; a timing, not a test.

``--train-step AGENT --data DIR`` instead profiles one training step of a diffusion-policy agent
on a demonstration set (batch drawing and collation, forward, backward, optimiser, EMA, as
:class:`vtbench.learning.trainer.Trainer` runs them), and the image encoder's share of it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import torch

from vtbench.learning.augment import center_crop, crop_size
from vtbench.learning.config import DiffusionConfig, ImageEncoderConfig, MLPConfig, UNetConfig
from vtbench.learning.diffusion import NoiseSchedule, ddim_sample
from vtbench.learning.encoders import ProprioMLP, ResNetEncoder, encode_frames
from vtbench.learning.unet import ConditionalUnet1D

ACTION_DIM = 7
PROPRIO_DIM = 10


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up: first-call allocations
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@torch.no_grad()
def measure(
    image: ImageEncoderConfig = ImageEncoderConfig(),
    proprio: MLPConfig = MLPConfig(),
    unet: UNetConfig = UNetConfig(),
    frames: int = 2,
    horizon: int = 6,
    ddim_steps: int = 10,
    repeats: int = 20,
    threads: int = 1,
) -> dict[str, Any]:
    """The numbers of the module docstring, as a dict."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    encoder = ResNetEncoder(image).eval()
    mlp = ProprioMLP(PROPRIO_DIM, proprio).eval()
    cond_dim = frames * (encoder.out_dim + mlp.out_dim)
    net = ConditionalUnet1D(ACTION_DIM, cond_dim, unet).eval()
    schedule = NoiseSchedule(DiffusionConfig(inference_steps=ddim_steps))
    side = crop_size(image.image_size, image.crop)
    images = torch.rand(1, frames, image.in_channels, image.image_size, image.image_size)
    state = torch.rand(1, frames, PROPRIO_DIM)

    def encode():
        crop = center_crop(images, side)
        return torch.cat([encode_frames(encoder, crop, 3), encode_frames(mlp, state, 1)], -1)

    cond = encode()
    chunk = torch.randn(1, horizon, ACTION_DIM)
    step = torch.tensor([50])
    gen = torch.Generator().manual_seed(0)

    def plan():
        return ddim_sample(net, schedule, (1, horizon, ACTION_DIM), encode(), generator=gen)

    return {
        "threads": threads,
        "image_encoder": {
            "config": image.__dict__,
            "params": params(encoder),
            "input": [frames, image.in_channels, side, side],
            "ms_per_window": _median_ms(lambda: encoder(center_crop(images[0], side)), repeats),
        },
        "proprio_mlp_params": params(mlp),
        "unet": {
            "config": unet.__dict__,
            "params": params(net),
            "cond_dim": cond_dim,
            "horizon": horizon,
            "ms_per_denoising_step": _median_ms(lambda: net(chunk, step, cond), repeats),
        },
        "ddim_plan": {"steps": ddim_steps, "ms": _median_ms(plan, repeats)},
    }


def profile_train_step(agent: str, data: str | Path, steps: int = 20, warmup: int = 5):
    """Median ms per phase of ``steps`` training steps of ``agent``'s recipe on ``data`` (after
    ``warmup`` steps; :attr:`Trainer.STEP_PHASES`), and of the image encoders' forward +
    backward on each step's crops."""
    import tempfile

    from vtbench.agents.checkpoint import TrainingContext
    from vtbench.agents.registry import get_agent_factory
    from vtbench.data.torch_dataset import WindowDataset
    from vtbench.learning.agent import tactile_fit_frames
    from vtbench.learning.augment import random_crop
    from vtbench.learning.policy import DiffusionPolicy, ObservationShapes
    from vtbench.learning.trainer import Trainer, batch_indices, collate, step_generator

    factory = get_agent_factory(agent)
    pc, cfg = factory.policy_config, factory.train_config
    if pc.observation.reads_object_state:
        raise ValueError(f"{agent} reads the object state: profile a camera agent")
    torch.set_num_threads(cfg.threads)
    ds = WindowDataset(data, "train", **DiffusionPolicy.window_kwargs(pc, None, cfg.action_key))
    shapes = ObservationShapes(image_size=ds[0][pc.observation.visual_keys[0]].shape[-1])
    torch.manual_seed(cfg.seed)
    policy = DiffusionPolicy(pc, shapes)
    policy.fit(tactile_fit_frames(ds, cfg.seed))
    with tempfile.TemporaryDirectory() as out:  # the trainer writes nothing unless it saves
        trainer = Trainer(policy, ds, ds, cfg, out, TrainingContext(agent, "", ""), {})
    encoder = policy.encoder

    def encoders_forward_backward(batch, generator) -> None:
        """The image encoders alone on this batch's crops, forward and backward."""
        total = 0.0
        for key, enc in encoder.images.items():
            total = (
                total
                + encode_frames(enc, random_crop(batch[key], encoder.crop, generator), 3).sum()
            )
        total.backward()
        encoder.zero_grad(set_to_none=True)

    times: dict[str, list[float]] = {}
    for s in range(warmup + steps):
        kept = times if s >= warmup else {}
        step = trainer.step
        trainer.train_step(kept)
        # Interleaved with the steps, so both see the same machine load.
        batch = collate(ds, batch_indices(cfg.seed, step, len(ds), cfg.batch_size))
        t0 = time.perf_counter()
        encoders_forward_backward(batch, step_generator(cfg.seed, step))
        if s >= warmup:
            times.setdefault("image_encoders", []).append((time.perf_counter() - t0) * 1e3)
    out = {k: statistics.median(v) for k, v in times.items()}
    out["step"] = sum(out[k] for k in Trainer.STEP_PHASES)
    return {"agent": agent, "batch_size": cfg.batch_size, "threads": cfg.threads, "ms": out}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="python -m vtbench.learning.bench", description=__doc__)
    p.add_argument("--width", type=int, default=ImageEncoderConfig.width)
    p.add_argument("--image-size", type=int, default=ImageEncoderConfig.image_size)
    p.add_argument(
        "--down-dims", default=",".join(map(str, UNetConfig.down_dims)), help="e.g. 32,64,128"
    )
    p.add_argument("--horizon", type=int, default=6)
    p.add_argument("--ddim-steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default="", help="also write the numbers to this file")
    p.add_argument("--train-step", metavar="AGENT", help="profile a training step of AGENT")
    p.add_argument("--data", help="the demonstration set of --train-step")
    a = p.parse_args(argv)
    if a.train_step:
        if not a.data:
            p.error("--train-step needs --data DIR (a demonstration set)")
        out = profile_train_step(a.train_step, a.data, a.repeats)
        ms = out["ms"]
        for k, v in ms.items():
            share = f" ({v / ms['step']:.0%} of a step)" if k != "step" else ""
            print(f"{k:32s} {v:8.1f} ms{share}")
        if a.json:
            Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
        return out
    out = measure(
        image=ImageEncoderConfig(width=a.width, image_size=a.image_size),
        unet=UNetConfig(down_dims=tuple(int(d) for d in a.down_dims.split(","))),
        horizon=a.horizon,
        ddim_steps=a.ddim_steps,
        repeats=a.repeats,
        threads=a.threads,
    )
    enc, net, plan = out["image_encoder"], out["unet"], out["ddim_plan"]
    print(
        f"image encoder  width {a.width}, {enc['input']} per window: {enc['params'] / 1e6:.2f}M "
        f"params, {enc['ms_per_window']:.2f} ms"
    )
    print(
        f"U-Net {a.down_dims}  horizon {a.horizon}, cond {net['cond_dim']}: "
        f"{net['params'] / 1e6:.2f}M params, {net['ms_per_denoising_step']:.2f} ms per step"
    )
    print(f"DDIM plan      {plan['steps']} steps + encoding: {plan['ms']:.2f} ms")
    if a.json:
        path = Path(a.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
