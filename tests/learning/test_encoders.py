"""Encoders: output shapes, GroupNorm only, spatial-softmax geometry, PCA against numpy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from vtbench.learning.augment import center_crop, crop_size, random_crop
from vtbench.learning.config import ImageEncoderConfig, PCAConfig, TactileConvConfig
from vtbench.learning.encoders import (
    MarkerConvEncoder,
    PCAEncoder,
    ProprioMLP,
    ResNetEncoder,
    SpatialSoftmax,
    encode_frames,
)


def test_resnet_shapes_and_no_batchnorm():
    enc = ResNetEncoder(ImageEncoderConfig(width=8, blocks=(1, 1), keypoints=4, out_dim=10))
    x = torch.rand(3, 2, 3, 32, 32)  # batch 3, 2 frames
    out = encode_frames(enc, x, 3)
    assert out.shape == (3, 20)
    assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in enc.modules())
    # Frames are encoded independently and concatenated in order.
    torch.testing.assert_close(out[:, 10:], enc(x[:, 1]))
    with pytest.raises(ValueError, match="at least one block"):
        ResNetEncoder(ImageEncoderConfig(blocks=(2, 0)))


def test_resnet18_width_64_has_resnet18s_size():
    n = sum(p.numel() for p in ResNetEncoder(ImageEncoderConfig(width=64)).parameters())
    assert 11.0e6 < n < 11.4e6  # torchvision's ResNet-18 trunk: 11.18M


def test_spatial_softmax_finds_the_peak():
    ss = SpatialSoftmax(1, 1)
    with torch.no_grad():
        ss.project.weight.fill_(1.0)
        ss.project.bias.zero_()
    x = torch.zeros(1, 1, 9, 5)
    x[0, 0, 2, 4] = 50.0  # row 2 of 9 -> y = -0.5, column 4 of 5 -> x = +1
    torch.testing.assert_close(ss(x), torch.tensor([[1.0, -0.5]]), atol=1e-4, rtol=0)


def test_pca_matches_numpy_and_is_saved_in_the_state_dict():
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(3, 24))
    samples = (rng.normal(size=(500, 3)) * [3.0, 2.0, 1.0]) @ basis + 0.01 * rng.normal(
        size=(500, 24)
    )
    fields = samples.reshape(500, 4, 2, 3)  # a tiny marker lattice
    pca = PCAEncoder(24, PCAConfig(components=3)).fit(fields)
    z = pca(torch.from_numpy(fields).float()).numpy()
    assert z.shape == (500, 3)
    np.testing.assert_allclose(z.std(0, ddof=1), 1.0, atol=1e-3)  # unit variance per component
    np.testing.assert_allclose(np.corrcoef(z.T), np.eye(3), atol=1e-3)  # decorrelated
    # The fitted axes span the generating subspace.
    axes = pca.axes.numpy()
    q = np.linalg.qr(basis.T)[0]
    assert np.linalg.norm(axes - axes @ q @ q.T) < 1e-2
    restored = PCAEncoder(24, PCAConfig(components=3))
    restored.load_state_dict(pca.state_dict())
    torch.testing.assert_close(
        restored(torch.from_numpy(fields[:5]).float()), torch.from_numpy(z[:5])
    )
    with pytest.raises(ValueError, match="needs more than 3 samples"):
        PCAEncoder(24, PCAConfig(components=3)).fit(fields[:3])


def test_pca_without_whitening_keeps_the_spectrum():
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(3, 24))
    samples = (rng.normal(size=(500, 3)) * [3.0, 2.0, 1.0]) @ basis
    pca = PCAEncoder(24, PCAConfig(components=3, whiten=False)).fit(samples)
    z = pca(torch.from_numpy(samples).float()).numpy()
    stds = z.std(0, ddof=1)
    assert abs(stds[0] - 1.0) < 1e-3 and 0.55 < stds[1] < 0.8 and 0.25 < stds[2] < 0.45


def test_marker_conv_and_proprio_mlp_shapes():
    conv = MarkerConvEncoder(TactileConvConfig(channels=(8, 16), out_dim=12))
    assert conv(torch.randn(5, 35, 20, 3)).shape == (5, 12)
    assert encode_frames(conv, torch.randn(2, 8, 35, 20, 3), 3).shape == (2, 96)
    mlp = ProprioMLP(10)
    assert encode_frames(mlp, torch.randn(4, 2, 10), 1).shape == (4, 2 * mlp.out_dim)


def test_crops():
    assert crop_size(64, 0.875) == 56
    images = torch.arange(2 * 2 * 1 * 8 * 8, dtype=torch.float32).reshape(2, 2, 1, 8, 8)
    g = torch.Generator().manual_seed(0)
    out = random_crop(images, 5, g)
    assert out.shape == (2, 2, 1, 5, 5)
    for b in range(2):  # one offset per sample, shared by its frames
        top, left = divmod(int(out[b, 0, 0, 0, 0] - images[b, 0, 0, 0, 0]), 8)
        torch.testing.assert_close(out[b], images[b, :, :, top : top + 5, left : left + 5])
    again = random_crop(images, 5, torch.Generator().manual_seed(0))
    assert torch.equal(out, again)  # seeded
    torch.testing.assert_close(center_crop(images, 4), images[..., 2:6, 2:6])
    with pytest.raises(ValueError, match="exceeds"):
        random_crop(images, 9)
