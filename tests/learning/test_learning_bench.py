"""The learning micro-benchmark runs and reports what it promises (no timing assertions)."""

from __future__ import annotations

import json

from vtbench.learning import bench


def test_bench_reports_sizes_and_costs(tmp_path, capsys):
    out = bench.main(
        [
            "--width",
            "8",
            "--image-size",
            "32",
            "--down-dims",
            "8,16",
            "--repeats",
            "1",
            "--json",
            str(tmp_path / "b.json"),
        ]
    )
    assert json.loads((tmp_path / "b.json").read_text()) == json.loads(json.dumps(out))
    assert out["image_encoder"]["input"] == [2, 3, 28, 28]
    assert out["unet"]["cond_dim"] == 2 * (64 + 32)
    assert out["unet"]["config"]["down_dims"] == (8, 16)
    for ms in (
        out["image_encoder"]["ms_per_window"],
        out["unet"]["ms_per_denoising_step"],
        out["ddim_plan"]["ms"],
    ):
        assert ms > 0
    assert "DDIM plan      10 steps" in capsys.readouterr().out


def test_the_training_step_profile_splits_a_step_into_its_phases(probe_dataset, tmp_path):
    import shutil

    root = tmp_path / "probe"
    shutil.copytree(probe_dataset, root)
    out = bench.profile_train_step("dp", root, steps=2, warmup=1)
    ms = out["ms"]
    phases = ("data", "forward", "backward", "optimizer", "ema")
    assert all(ms[k] > 0 for k in phases) and out["agent"] == "dp"
    assert abs(ms["step"] - sum(ms[k] for k in phases)) < 1e-9
    assert ms["image_encoders"] > 0
