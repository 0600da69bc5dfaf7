"""The visuo-tactile world model: the masked loss, tactile-only prediction, the weight maps and
the condition's action encodings."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from vtbench.omnivta.world_model import WorldModel, WorldModelConfig
from vtbench.omnivta.world_model.data import encode_actions, weight_maps, wrist_camera

TACTILE, VISUAL, ACTION_STEPS = (2, 4, 5, 3), (4, 3, 3), 8


def small(**kw) -> WorldModel:
    torch.manual_seed(0)
    cfg = WorldModelConfig(width=16, depth=1, heads=2, **kw)
    return WorldModel(cfg, TACTILE, VISUAL, ACTION_STEPS)


def batch(model: WorldModel, b: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    k = model.cfg.history + model.cfg.horizon
    dim = 2 if model.cfg.action_encoding == "2d" else 3
    return {
        "tactile": torch.randn(b, k, *TACTILE, generator=g),
        "visual": torch.randn(b, k, *VISUAL, generator=g),
        "action": torch.randn(b, ACTION_STEPS, dim, generator=g),
        "dyn": torch.rand(b, k, TACTILE[0], *TACTILE[2:], generator=g),
        "amp": torch.rand(b, k, TACTILE[0], *TACTILE[2:], generator=g),
    }


def _loss_with_output_offset(model, data, steps: slice) -> dict[str, torch.Tensor]:
    """The loss when the streams' outputs are shifted by 10 on the latent steps ``steps``."""
    streams = [model.tactile, model.visual]
    originals = [s.forward for s in streams]

    def shifted(forward):
        def run(x, mask, cond):
            out = forward(x, mask, cond).clone()
            out[:, steps] += 10.0
            return out

        return run

    try:
        for s, f in zip(streams, originals, strict=True):
            s.forward = shifted(f)
        return model.loss(data, torch.Generator().manual_seed(1))
    finally:
        for s, f in zip(streams, originals, strict=True):
            s.forward = f


@pytest.mark.parametrize("objective", ["diffusion", "mse"])
def test_the_masked_loss_ignores_the_conditioning_frames(objective):
    """Whatever the network returns on the conditioning steps (mask 1) leaves every term of the
    loss unchanged; the same change on a generated step changes it."""
    model = small(objective=objective)
    data = batch(model)
    c = model.cfg.history
    base = model.loss(data, torch.Generator().manual_seed(1))
    on_history = _loss_with_output_offset(model, data, slice(0, c))
    for name, value in base.items():
        assert torch.equal(on_history[name], value), name
    on_future = _loss_with_output_offset(model, data, slice(c, c + 1))
    assert on_future["loss"] > base["loss"] + 1.0


def test_the_weighted_terms_follow_their_maps():
    """With the dynamic and amplitude maps at zero the weighted terms vanish; at one they equal
    the plain masked diffusion term (the paper's L_dyn and L_amp are that error, reweighted)."""
    model = small()
    data = batch(model)
    g = torch.Generator
    zero = model.loss({**data, "dyn": data["dyn"] * 0, "amp": data["amp"] * 0}, g().manual_seed(2))
    one = model.loss(
        {**data, "dyn": torch.ones_like(data["dyn"]), "amp": torch.ones_like(data["amp"])},
        g().manual_seed(2),
    )
    assert zero["dyn"] == 0 and zero["amp"] == 0
    torch.testing.assert_close(one["dyn"], one["tactile"])
    torch.testing.assert_close(one["amp"], one["tactile"])
    assert set(small(joint_generation=False).loss(data, g().manual_seed(2))) == {
        "loss",
        "tactile",
        "dyn",
        "amp",
    }


def test_prediction_reads_only_the_conditioning_steps_and_is_seeded():
    model = small()
    data = batch(model, b=2)
    c = model.cfg.history
    first = model.predict(data, torch.Generator().manual_seed(3))
    assert first.shape == (2, model.cfg.horizon, *TACTILE)
    changed = {k: v.clone() for k, v in data.items()}
    changed["tactile"][:, c:] += 5.0
    changed["visual"][:, c:] += 5.0
    torch.testing.assert_close(model.predict(changed, torch.Generator().manual_seed(3)), first)
    history = {k: v.clone() for k, v in data.items()}
    history["tactile"][:, c - 1] += 1.0
    for p in model.parameters():  # adaLN-Zero: a fresh model's blocks and head are zero
        if not p.any():
            p.data.normal_(0.0, 0.2)
    a = model.predict(data, torch.Generator().manual_seed(3))
    b = model.predict(history, torch.Generator().manual_seed(3))
    assert not torch.allclose(a, b)


def test_weight_maps_are_the_clipped_change_and_magnitude_pooled_to_the_latent_map():
    fields = torch.zeros(2, 8, 4, 4, 3)
    fields[0, :, :2, :2, 2] = 0.5  # a static press on pad 0's top-left quarter
    fields[1, 4:, :, :, 0] = 3.0  # pad 1 jumps at frame 4 (beyond the clip)
    dyn, amp = weight_maps(fields, (2, 2))
    assert dyn.shape == amp.shape == (2, 2, 2, 2)
    assert torch.all(dyn[0] == 0)  # nothing changes on pad 0
    torch.testing.assert_close(amp[0, :, 0, 0], torch.full((2,), 0.5))
    assert torch.all(amp[0, :, 1, 1] == 0)
    # pad 1: one changed frame (3 -> clipped to 1) of four in latent step 0, none in step 1
    torch.testing.assert_close(dyn[1, 0], torch.full((2, 2), 0.25))
    assert torch.all(dyn[1, 1] == 0) and torch.all(amp[1, 1] == 1)


def test_action_encodings_of_the_end_effector_history():
    cam = wrist_camera("xarm7")
    rot = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # pointing down
    proprio = np.zeros((8, 10), np.float32)
    proprio[:, 0] = np.linspace(0.0, 0.014, 8)
    proprio[:, 2] = 0.2
    proprio[:, 3:6], proprio[:, 6:9] = rot[:, 0], rot[:, 1]
    rel = encode_actions(proprio, "3d_rel", cam)
    np.testing.assert_allclose(rel[-1], 0.0)
    np.testing.assert_allclose(rel[0], [-0.014, 0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(encode_actions(proprio, "3d_abs", cam), proprio[:, :3])
    px = encode_actions(proprio, "2d", cam)
    assert px.shape == (8, 2) and np.all(np.abs(px) <= 1.0)
    # the TCP rides with the camera: the current one is at a fixed pixel wherever the hand is
    moved = proprio.copy()
    moved[:, :3] += [0.1, -0.05, 0.03]
    np.testing.assert_allclose(encode_actions(moved, "2d", cam)[-1], px[-1], atol=1e-5)
    # the hand moved along its x (image up): past positions lie below the current one
    assert np.all(np.diff(px[:, 1]) < 0)
    with pytest.raises(ValueError, match="action_encoding"):
        WorldModelConfig(action_encoding="polar")


def echo_episodes(n: int, seed: int, steps: int = 8) -> list:
    """Episodes of one window each, whose tactile latents are ``a, b, a, a, a, ...`` for random
    maps ``a`` and ``b``: the future repeats the first conditioning step, so a predictor that
    reads the conditioning steps beats holding the last latent (``b``) by far."""
    from vtbench.omnivta.world_model.data import EpisodeLatents

    rng = np.random.default_rng(seed)
    flat = (steps, TACTILE[0], *TACTILE[2:])
    out = []
    for i in range(n):
        a, b = rng.normal(size=(2, *TACTILE))
        tactile = np.stack([a, b] + [a] * (steps - 2)).astype(np.float16)
        visual = rng.normal(size=(steps, *VISUAL)).astype(np.float16)
        proprio = np.tile(np.r_[0, 0, 0.2, 1, 0, 0, 0, -1, 0, 1], (4 * steps, 1))
        ones = np.ones(flat, np.float16)
        out.append(EpisodeLatents("probe", f"ep{i}", "xarm7", tactile, visual, ones, ones, proprio))
    return out


def test_the_deterministic_predictor_learns_an_echo_through_the_trainer_and_loads(tmp_path):
    """Through the one trainer with the world model's held-out metric, the MSE objective beats
    holding the last latent on echoes it has not seen; the checkpoint loads by component name."""
    from vtbench.omnivta.world_model.data import LatentWindows
    from vtbench.omnivta.world_model.training import LatentError, build_model

    from vtbench.agents.checkpoint import TrainingContext
    from vtbench.learning.components import load_component
    from vtbench.learning.config import EMAConfig, OptimConfig
    from vtbench.learning.trainer import TrainConfig, Trainer

    cfg = WorldModelConfig(width=32, depth=1, heads=2, objective="mse", action_encoding="3d_rel")
    train_set = LatentWindows(echo_episodes(200, 0), cfg.history, cfg.horizon, 1, "3d_rel")
    val_set = LatentWindows(echo_episodes(20, 1), cfg.history, cfg.horizon, 3, "3d_rel")
    torch.manual_seed(0)
    model = build_model(cfg, train_set)
    eps = train_set.episodes
    model.fit(np.concatenate([e.tactile for e in eps]), np.concatenate([e.visual for e in eps]))
    steps = 150
    trainer = Trainer(
        model,
        train_set,
        val_set,
        TrainConfig(
            steps=steps,
            batch_size=16,
            eval_every=steps,
            eval_windows=32,
            storage_dtype="float32",
            optim=OptimConfig(lr=3e-3, warmup_steps=10, total_steps=steps),
            ema=EMAConfig(max_decay=0.9),  # a short run: an EMA that keeps up
        ),
        tmp_path,
        TrainingContext(family="probe", sensor="xense", embodiment="xarm7"),
        configs={"model": cfg},
        extra={
            "component": "world_model_mse",
            "shapes": {"tactile": list(TACTILE), "visual": list(VISUAL), "action_steps": 8},
        },
        progress=False,
        metric=LatentError(),
    )
    trainer.run()
    row = trainer.evals[-1]
    assert all(v < 0.3 * r for v, r in zip(row["rmse"], row["hold_last_rmse"], strict=True)), row
    loaded = load_component("world_model_mse", tmp_path / "model.pt")
    sample = {k: v[None] for k, v in val_set[0].items()}
    torch.testing.assert_close(loaded.predict(sample), trainer.ema.model.eval().predict(sample))


COMMITTED = Path(__file__).resolve().parents[2] / "leaderboard" / "components"


def test_the_committed_prediction_table_recomputes_on_its_slice():
    """The committed table's held-out slice (one window per family, committed beside it),
    re-predicted and re-scored from the committed checkpoints, matches within the stated
    tolerance; the table names the checkpoints that made it."""
    from vtbench.omnivta.world_model.table import CI_TOLERANCE, ci_scores

    from vtbench.agents.checkpoint import load_model_checkpoint
    from vtbench.learning.components import get_component

    path = COMMITTED / "world_model.json"
    assert path.exists(), "leaderboard/components/world_model.json is not committed"
    doc = json.loads(path.read_text())
    sha = load_model_checkpoint(get_component("world_model").checkpoint).sha256
    assert doc["models"]["VTWM"].split("sha256 ")[1].startswith(sha[:12])
    committed = doc["ci_slice"]["scores"]
    got = ci_scores(COMMITTED)
    assert set(got) == set(committed) and got
    for family, methods in committed.items():
        for method, steps in methods.items():
            for step, scores in steps.items():
                for metric in ("l2", "cos"):
                    assert got[family][method][step][metric] == pytest.approx(
                        scores[metric], abs=CI_TOLERANCE, nan_ok=True
                    ), (family, method, step, metric)


def test_cached_latents_are_keyed_by_the_set_not_only_by_file_names(tmp_path):
    """The unseen-position set holds the same relative file names as the standard sets; its
    latents must not be read from their cache (a different manifest is a different set)."""
    from vtbench.omnivta.world_model.data import _dataset_identity

    a, b, c = (tmp_path / n for n in "abc")
    for root, text in ((a, "one"), (b, "two"), (c, "one")):
        root.mkdir()
        (root / "manifest.json").write_text(text)
    assert _dataset_identity(a) != _dataset_identity(b)
    assert _dataset_identity(a) == _dataset_identity(c)
    bare = tmp_path / "bare"
    bare.mkdir()
    assert _dataset_identity(bare) not in (_dataset_identity(a), _dataset_identity(b))
