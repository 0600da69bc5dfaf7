"""The copycat probe: linear probes of what the inputs reveal about the previous action."""

import numpy as np
import pytest

from vtbench.learning.diagnostics import FEATURE_SETS, copycat_markdown, copycat_probe, ridge_r2


def test_ridge_r2_is_one_for_a_linear_target_and_near_zero_for_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 5))
    y = np.stack([x @ [1.0, -2.0, 0.0, 0.5, 0.0], rng.normal(size=400), np.ones(400)], 1)
    r2 = ridge_r2(x[:300], y[:300], x[300:], y[300:])
    assert r2[0] > 0.99 and abs(r2[1]) < 0.1 and np.isnan(r2[2])


def test_the_probe_scores_every_feature_set_for_both_targets(probe_dataset, tmp_path):
    import shutil

    root = tmp_path / "probe"
    shutil.copytree(probe_dataset, root)
    (root / "norm_stats.json").unlink(missing_ok=True)
    with pytest.warns(UserWarning, match="no held-out"):
        rows = copycat_probe(root, "probe")
    assert [(r["target"], r["features"]) for r in rows] == [
        (t, f) for t in ("previous", "current") for f in FEATURE_SETS
    ]
    # On training windows a superset of features never fits worse (ridge, nearly unpenalised).
    by = {(r["target"], r["features"]): r["r2"] for r in rows}
    z = 2  # the probe moves in z
    assert by[("previous", "proprio+state+tactile")][z] >= by[("previous", "proprio")][z] - 1e-3
    table = copycat_markdown(rows)
    assert (
        table.startswith("| target | features | R2 x |")
        and "| previous action | tactile |" in table
    )


def test_the_perception_probe_scores_a_camera_policy_per_object_state_column(
    probe_dataset, tmp_path
):
    import shutil

    from vtbench.learning.agent import DiffusionPolicyAgent
    from vtbench.learning.config import ImageEncoderConfig, MLPConfig, UNetConfig
    from vtbench.learning.diagnostics import PERCEPTION_SETS, perception_markdown, perception_probe
    from vtbench.learning.policy import DiffusionPolicyConfig, ObservationConfig
    from vtbench.learning.trainer import TrainConfig

    class TinyCamera(DiffusionPolicyAgent):
        name = "tiny_camera"
        policy_config = DiffusionPolicyConfig(
            observation=ObservationConfig(visual_keys=("rgb_wrist",)),
            image=ImageEncoderConfig(width=8, blocks=(1,), keypoints=4, out_dim=8, image_size=32),
            proprio=MLPConfig(hidden=(16,), out_dim=8),
            unet=UNetConfig(down_dims=(16, 32), step_embed_dim=16),
        )
        train_config = TrainConfig(steps=4, batch_size=8, checkpoint_every=4, eval_every=4)

    root = tmp_path / "probe"
    shutil.copytree(probe_dataset, root)
    (root / "norm_stats.json").unlink(missing_ok=True)
    with pytest.warns(UserWarning, match="no held-out"):
        TinyCamera.train("probe", root, tmp_path / "run", progress=False)
    result = perception_probe(root, "probe", tmp_path / "run" / "model.pt", limit=200)
    assert result["columns"] == [
        *(f"indenter_pos[{i}]" for i in range(3)),
        *(f"indenter_quat[{i}]" for i in range(4)),
        "half_height",
    ]
    assert set(result["r2"]) == set(result["rmse"]) == set(PERCEPTION_SETS)
    z = 2  # the indenter moves in z; on training windows more features never fit worse
    assert result["r2"]["image+proprio"][z] >= result["r2"]["proprio"][z] - 1e-3
    assert result["rmse"]["image+proprio"][z] <= result["spread"][z] + 1e-9
    assert perception_markdown(result).startswith("| object state | spread | R2 proprio |")
