"""Model checkpoints: round trip, float16 storage, damaged or foreign files, compatibility."""

from __future__ import annotations

import pytest
import torch

from vtbench.agents import checkpoint as ck
from vtbench.learning.config import (
    DiffusionConfig,
    ImageEncoderConfig,
    UNetConfig,
    config_from_dict,
)
from vtbench.learning.normalize import MinMaxNormalizer
from vtbench.learning.unet import ConditionalUnet1D

CONTEXT = ck.TrainingContext(
    family="wipe", sensor="xense", embodiment="xarm7", image_size=64, dataset_hash="ab" * 32
)
UNET = UNetConfig(down_dims=(8, 16), step_embed_dim=8)


def save(path, storage_dtype="float32", unet=UNET):
    net = ConditionalUnet1D(7, 6, unet)
    norm = MinMaxNormalizer([-1.0] * 7, [1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
    digest = ck.save_model_checkpoint(
        path,
        net.state_dict(),
        configs={"unet": unet, "diffusion": DiffusionConfig(), "image": ImageEncoderConfig()},
        normalizer={"action": norm.stats()},
        context=CONTEXT,
        extra={"steps": 12},
        storage_dtype=storage_dtype,
    )
    return net, digest


def test_round_trip_rebuilds_the_model(tmp_path):
    path = tmp_path / "dp.pt"
    net, digest = save(path)
    got = ck.load_model_checkpoint(path)
    assert got.sha256 == digest == ck.checkpoint_hash(path)
    assert got.context == CONTEXT and got.context.image_size == (64, 64)
    assert got.extra == {"steps": 12} and got.storage_dtype == "float32"
    assert got.commit  # the commit that trained it ('unknown' outside a checkout)
    unet_cfg = config_from_dict(UNetConfig, got.configs["unet"])
    assert unet_cfg == UNET
    assert config_from_dict(ImageEncoderConfig, got.configs["image"]) == ImageEncoderConfig()
    rebuilt = ConditionalUnet1D(7, 6, unet_cfg)
    rebuilt.load_state_dict(got.state_dict)
    x, c = torch.randn(2, 6, 7), torch.randn(2, 6)
    torch.testing.assert_close(rebuilt(x, torch.tensor([1, 2]), c), net(x, torch.tensor([1, 2]), c))
    norm = MinMaxNormalizer.from_stats(got.normalizer["action"])
    assert norm.constant.tolist() == [False] * 3 + [True] * 2 + [False] * 2


def test_float16_storage_halves_the_file_and_loads_as_float32(tmp_path):
    unet = UNetConfig(down_dims=(32, 64), step_embed_dim=32)  # weights outweigh the zip records
    save(tmp_path / "full.pt", unet=unet)
    net, _ = save(tmp_path / "half.pt", storage_dtype="float16", unet=unet)
    full, half = (tmp_path / "full.pt").stat().st_size, (tmp_path / "half.pt").stat().st_size
    assert half < 0.6 * full
    got = ck.load_model_checkpoint(tmp_path / "half.pt")
    assert got.storage_dtype == "float16"
    for key, value in net.state_dict().items():
        assert got.state_dict[key].dtype == value.dtype
        torch.testing.assert_close(got.state_dict[key], value, atol=2e-3, rtol=1e-3)
    with pytest.raises(ValueError, match=r"state_dict\['w'\] overflows float16"):
        ck.save_model_checkpoint(
            tmp_path / "big.pt",
            {"w": torch.tensor([1e6])},
            configs={},
            normalizer={},
            context=CONTEXT,
            storage_dtype="float16",
        )


def test_truncated_checkpoint_names_the_file(tmp_path):
    path = tmp_path / "dp.pt"
    save(path)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ck.CheckpointError, match=r"dp\.pt is truncated"):
        ck.load_model_checkpoint(path)


def test_foreign_checkpoints_name_the_file(tmp_path):
    # another program's torch file, given a matching checksum
    other = tmp_path / "other.pt"
    torch.save({"model": {"w": torch.zeros(2)}, "epoch": 3}, other)
    ck.write_sidecar(other)
    with pytest.raises(ck.CheckpointError, match=r"other\.pt is not a vtbench checkpoint"):
        ck.load_model_checkpoint(other)
    # a vtbench checkpoint that holds no model (plain save_checkpoint)
    plain = tmp_path / "plain.pt"
    ck.save_checkpoint(plain, {"w": torch.zeros(2)}, {"agent": "x"})
    with pytest.raises(ck.CheckpointError, match=r"plain\.pt is not a model checkpoint"):
        ck.load_model_checkpoint(plain)
    # not a torch file at all
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint" * 10)
    ck.write_sidecar(junk)
    with pytest.raises(
        ck.CheckpointError, match=r"junk\.pt is not a vtbench checkpoint: not the zip"
    ):
        ck.load_model_checkpoint(junk)


def test_compatibility_check_names_both_settings(tmp_path):
    path = tmp_path / "dp.pt"
    save(path)
    got = ck.load_model_checkpoint(path)
    ck.check_compatible(got, family="wipe", sensor="xense", embodiment="xarm7", image_size=(64, 64))
    ck.check_compatible(got)  # nothing requested, nothing checked
    cases = {
        "family": ("peel", "family 'wipe' (requested 'peel')"),
        "sensor": ("gelsight_mini", "sensor 'xense' (requested 'gelsight_mini')"),
        "embodiment": ("tacumi", "embodiment 'xarm7' (requested 'tacumi')"),
        "image_size": (96, "image_size (64, 64) (requested (96, 96))"),
    }
    for name, (value, message) in cases.items():
        with pytest.raises(ck.CheckpointMismatchError) as err:
            ck.check_compatible(got, **{name: value})
        assert "dp.pt" in str(err.value) and message in str(err.value)
    with pytest.raises(ck.CheckpointMismatchError, match=r"sensor .*; embodiment"):
        ck.check_compatible(got, sensor="tac3d", embodiment="tacumi")


def test_a_model_trained_on_both_embodiments_runs_on_either(tmp_path):
    both = ck.TrainingContext("grasp", "xense", ["xarm7", "tacumi"], (48, 64))
    path = tmp_path / "both.pt"
    ck.save_model_checkpoint(path, {}, configs={}, normalizer={}, context=both)
    got = ck.load_model_checkpoint(path)
    assert got.context == both and got.context.embodiment == ("xarm7", "tacumi")
    for embodiment in ("xarm7", "tacumi"):
        ck.check_compatible(got, embodiment=embodiment, image_size=(48, 64))
    with pytest.raises(ck.CheckpointMismatchError, match=r"embodiment \('xarm7', 'tacumi'\)"):
        ck.check_compatible(got, embodiment="ur5")
