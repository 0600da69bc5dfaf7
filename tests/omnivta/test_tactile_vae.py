"""TactileVAE: a causal encoder, an implicit decoder that serves any lattice, targets, overfit."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from vtbench.omnivta.tactile_vae import TactileVAE, TactileVAEConfig
from vtbench.omnivta.tactile_vae.modeling import field_at, lattice_points

from vtbench.sensors.specs import SENSORS


def test_the_encoder_is_causal():
    """Changing a frame changes the latent step that covers it and the later ones, never an
    earlier one (frames 4k..4k+3 make latent step k)."""
    torch.manual_seed(0)
    vae = TactileVAE(TactileVAEConfig(width=8, latent_dim=4)).eval()
    frames = torch.randn(1, 12, 35, 20, 3)
    before, _ = vae.encode(frames)
    later = frames.clone()
    later[:, 5] += 1.0  # in latent step 1
    after, _ = vae.encode(later)
    assert torch.equal(after[:, 0], before[:, 0])
    assert not torch.equal(after[:, 1], before[:, 1])
    assert not torch.equal(after[:, 2], before[:, 2])  # the past reaches the future
    with pytest.raises(ValueError, match="multiple of 4"):
        vae.encode(frames[:, :6])


@pytest.mark.parametrize("sensor", sorted(SENSORS))
def test_one_model_serves_every_sensor_lattice(sensor):
    spec = SENSORS[sensor]
    vae = TactileVAE(TactileVAEConfig(width=8, latent_dim=4))
    frames = torch.randn(2, 8, spec.rows, spec.cols, 3)
    mean, logvar = vae.encode(frames)
    assert mean.shape[:3] == (2, 2, 4) and mean.shape == logvar.shape
    assert vae.reconstruct(frames).shape == frames.shape


def test_targets_are_the_markers_at_the_markers_and_bilinear_between():
    rng = np.random.default_rng(0)
    frames = torch.from_numpy(rng.normal(size=(3, 9, 7, 3)).astype(np.float32))
    pts = lattice_points(9, 7)
    at = field_at(frames, pts.expand(3, -1, -1))
    assert torch.allclose(at, frames.reshape(3, -1, 3), atol=1e-6)
    # Half-way between markers (r, c) and (r, c + 1): their mean.
    mid = (pts[10] + pts[11]) / 2
    between = field_at(frames, mid.expand(3, 1, 2))[:, 0]
    assert torch.allclose(between, (frames[:, 1, 3] + frames[:, 1, 4]) / 2, atol=1e-6)


def slide_windows(sensor: str = "xense") -> torch.Tensor:
    """Real marker fields: an indenter pressed and slid across the pad (the probe bench)."""
    from vtbench.sensors.probe import BenchConfig, ProbeBench

    bench = ProbeBench(BenchConfig(sensor=sensor, indenter="sphere"))
    bench.reset(0)
    frames = np.stack(bench.slide(2.0, 0.004, steps=32)).astype(np.float32)
    return torch.from_numpy(frames).reshape(4, 8, *frames.shape[1:])


def test_the_implicit_decoder_learns_a_field_and_interpolates_between_markers():
    """Overfitted on a slide, the decoder queried at the markers returns the markers, and
    queried half-way between two markers returns about their interpolation."""
    torch.manual_seed(0)
    windows = slide_windows()
    vae = TactileVAE(TactileVAEConfig(width=16, latent_dim=8, queries_per_frame=256))
    vae.fit(windows.reshape(-1, *windows.shape[2:]).numpy())
    opt = torch.optim.Adam(vae.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    first = None
    for _ in range(300):
        out = vae.loss(windows, gen)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        first = first if first is not None else float(out["recon"])
    assert float(out["recon"]) < 0.1 * first
    vae.eval()
    with torch.no_grad():
        recon = vae.reconstruct(windows)
        spread = windows.std()
        assert (recon - windows).pow(2).mean().sqrt() < 0.25 * spread
        rows, cols = windows.shape[2:4]
        pts = lattice_points(rows, cols)
        mid = (pts[:-1] + pts[1:]) / 2  # between row-neighbours (and across row ends: skip those)
        keep = (torch.arange(len(pts) - 1) % cols) != cols - 1
        mean, _ = vae.encode(windows)
        decoded = vae.decode(mean, mid[keep])
        truth = field_at(windows.flatten(0, 1), mid[keep].expand(len(windows) * 8, -1, -1))
        err = (decoded.flatten(0, 1) - truth).pow(2).mean().sqrt()
        assert err < 0.3 * spread


@pytest.mark.parametrize("decoder", ["implicit", "grid", "grid_pe"])
@pytest.mark.parametrize("spatial", [True, False])
def test_the_ablation_variants_encode_and_decode_every_lattice(decoder, spatial):
    """The paper's ablations: a decoder without query points (with or without positional
    channels) and a latent of one token per step instead of a feature map."""
    torch.manual_seed(0)
    vae = TactileVAE(
        TactileVAEConfig(width=8, latent_dim=4, decoder=decoder, spatial_latent=spatial)
    )
    for spec in SENSORS.values():
        frames = torch.randn(2, 8, spec.rows, spec.cols, 3)
        mean, _ = vae.encode(frames)
        assert (mean.shape[-2:] == (1, 1)) != spatial
        assert vae.reconstruct(frames).shape == frames.shape
        loss = vae.loss({spec.name: frames}, torch.Generator().manual_seed(0))["loss"]
        loss.backward()
        assert torch.isfinite(loss)
    if decoder != "implicit":
        with pytest.raises(ValueError, match="no query points"):
            vae.decode(mean, lattice_points(3, 3))
    with pytest.raises(ValueError, match="valid: implicit, grid, grid_pe"):
        TactileVAE(TactileVAEConfig(decoder="conv"))
