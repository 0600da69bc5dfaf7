"""TactileVAE training: probe sessions, tactile clips of several lattices, the field metrics,
and a run through the shared trainer that learns and resumes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from vtbench.omnivta.tactile_vae import TactileVAE, TactileVAEConfig
from vtbench.omnivta.tactile_vae.training import load_model

from vtbench.agents.checkpoint import TrainingContext
from vtbench.data.tactile_clips import CONTACT_MM, ClipSource, TactileClips, touching_span
from vtbench.learning.components import load_component
from vtbench.learning.config import OptimConfig, config_from_dict
from vtbench.learning.reconstruction import ReconstructionError, frame_errors
from vtbench.learning.trainer import TrainConfig, Trainer
from vtbench.sensors.probe import random_session


def test_a_probe_session_is_a_seeded_touch_that_starts_and_ends_free():
    a, b, c = random_session("tac3d", 3), random_session("tac3d", 3), random_session("tac3d", 4)
    assert a.shape == (80, 20, 20, 3) and np.array_equal(a, b) and not np.array_equal(a, c)
    peak = np.abs(a).max(axis=(1, 2, 3))
    assert peak.max() > 10 * CONTACT_MM
    assert peak[:4].max() < CONTACT_MM and peak[-2:].max() < CONTACT_MM  # before and after


def test_clips_batch_per_sensor_and_cut_the_touching_span():
    fields = np.zeros((40, 9, 7, 3), np.float32)
    fields[15:20, 4, 3, 2] = 0.5
    assert touching_span(fields, margin=8) == slice(7, 28)
    assert touching_span(np.zeros_like(fields)) is None
    sources = [
        ClipSource("gelsight_mini", "probe", "a", fields),
        ClipSource("tac3d", "probe", "b", np.ones((16, 20, 20, 3), np.float32)),
    ]
    clips = TactileClips(sources, frames=8, stride=4)
    assert len(clips) == 9 + 3  # starts 0..32 and 0..8 every 4
    batch = TactileClips.collate([clips[0], clips[10], clips[1]])
    assert list(batch) == ["gelsight_mini", "tac3d"]
    assert batch["gelsight_mini"].shape == (2, 8, 9, 7, 3) and batch["tac3d"].shape[0] == 1
    assert clips.summary() == {"probe/gelsight_mini": 9, "probe/tac3d": 3}


def test_field_l2_and_cosine_follow_their_definitions():
    rng = np.random.default_rng(0)
    true = rng.normal(size=(2, 5, 4, 3))
    true[1] = 0.0  # a frame with no touching marker: no cosine
    l2, cos = frame_errors(np.zeros_like(true), true)
    assert l2[0] == pytest.approx(np.sqrt((np.linalg.norm(true[0], axis=-1) ** 2).mean()))
    l2, cos = frame_errors(true, true)
    assert np.allclose(l2, 0.0) and cos[0] == pytest.approx(1.0) and np.isnan(cos[1])
    flipped = true.copy()
    flipped[0, 0, 0] *= -1  # one marker of 20 reversed
    assert frame_errors(flipped, true)[1][0] == pytest.approx(18 / 20)


def test_the_vae_learns_two_lattices_through_the_trainer_and_resumes(tmp_path, monkeypatch):
    """Through the one trainer, on batches of two sensors' lattices, reconstructions of real
    probe touches fall well below the zero field's error; a run cut in two ends with the same
    weights as one that was not."""
    sources = [
        ClipSource(s, "probe", f"{s}/{k}", random_session(s, k))
        for s in ("gelsight_mini", "tac3d")
        for k in (0, 3)
    ]
    train_set = TactileClips(sources)
    cfg = TrainConfig(
        steps=80,
        batch_size=16,
        checkpoint_every=40,
        eval_every=80,
        eval_windows=64,
        storage_dtype="float32",
        optim=OptimConfig(lr=3e-3, warmup_steps=10, total_steps=80),
    )
    metric = ReconstructionError(train_set.sensors)
    context = TrainingContext(family="probe", sensor=("gelsight_mini", "tac3d"), embodiment="bench")

    def run(out, resume=False):
        torch.manual_seed(0)
        vae = TactileVAE(TactileVAEConfig(width=8, latent_dim=4))
        vae.fit(train_set.all_fields())
        trainer = Trainer(
            vae,
            train_set,
            train_set,
            cfg,
            out,
            context,
            configs={"model": vae.cfg},
            extra={"component": "tactile_vae"},
            progress=False,
            metric=metric,
        )
        trainer.run(resume=resume)
        return trainer

    whole = run(tmp_path / "whole")
    row = whole.evals[-1]
    assert all(v < 0.7 * r for v, r in zip(row["l2_mm"], row["zero_l2_mm"], strict=True)), row
    original = Trainer.train_step

    def killed_at_40(self):
        if self.step == 40:
            raise KeyboardInterrupt("signal 15")
        return original(self)

    monkeypatch.setattr(Trainer, "train_step", killed_at_40)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "cut")
    monkeypatch.setattr(Trainer, "train_step", original)
    resumed = run(tmp_path / "cut", resume=True)
    for k, v in whole.ema.model.state_dict().items():
        assert torch.equal(v, resumed.ema.model.state_dict()[k]), k
    loaded, ckpt = load_model(tmp_path / "whole" / "model.pt")
    assert ckpt.context.sensor == ("gelsight_mini", "tac3d")
    by_name = load_component("tactile_vae", tmp_path / "whole" / "model.pt")
    assert torch.equal(by_name.scale, loaded.scale)
    clip = train_set[0]["frames"][None]
    assert torch.equal(loaded.reconstruct(clip), whole.ema.model.reconstruct(clip))
    assert (tmp_path / "whole" / "eval.csv").read_text().startswith("step,dim,l2_mm,zero_l2_mm")


def test_the_reconstruction_table_scores_every_method_on_held_out_clips(tmp_path, monkeypatch):
    """The table command end to end on probe-bench clips of one sensor: PCA, PointNet-AE and the
    TactileVAE scored on the same held-out clips, the untrained ablations listed with the
    command that trains them."""
    from vtbench.omnivta.tactile_vae.table import reconstruction_table, write_table
    from vtbench.omnivta.tactile_vae.training import ClipRecipe, train

    monkeypatch.chdir(tmp_path)
    recipe = ClipRecipe(
        families=(), sensors=("gelsight_mini",), probe_sessions=4, held_out_probe_sessions=2
    )
    cfg = TrainConfig(
        steps=4, batch_size=8, eval_every=4, eval_windows=8, optim=OptimConfig(total_steps=4)
    )
    for model in ("tactile_vae", "tactile_pointnet"):
        train(model, out=f"runs/{model}", recipe=recipe, train_config=cfg, progress=False)
    doc = reconstruction_table("runs/tactile_vae/model.pt", "runs/tactile_pointnet/model.pt")
    assert doc["columns"] == ["probe gelsight_mini"]
    col = "probe gelsight_mini"
    rows = doc["rows"]
    assert list(rows) == ["PCA", "PCA-15", "PointNet-AE", "TactileVAE"]
    assert rows["PCA"][col]["l2"] < 0.8 * doc["zero_l2"][col]  # 12 components of a 9 x 7 field
    assert all(0.0 <= r[col]["l2"] and -1.0 <= r[col]["cos"] <= 1.0 for r in rows.values())
    assert set(doc["ablation"]["not_trained"]) == {
        "w/o implicit decoder",
        "w/ position embedding",
        "w/o spatial feature map",
    }
    md = write_table(doc, "components")
    assert "| PCA |" in md.read_text() and "--set model.decoder=grid" in md.read_text()
    assert json.loads((tmp_path / "components" / "tactile_vae.json").read_text()) == json.loads(
        json.dumps(doc)
    )
    assert set(doc["ci_slice"]) == {"tactile_vae", "tactile_pointnet"}


COMMITTED_TABLE = (
    Path(__file__).resolve().parents[2] / "leaderboard" / "components" / "tactile_vae.json"
)


def test_the_committed_table_recomputes_on_its_slice_from_the_committed_checkpoints():
    """The committed table's held-out probe slice, re-scored from the committed checkpoints
    (which must be the ones the table names), matches within the stated tolerance."""
    assert COMMITTED_TABLE.exists(), "leaderboard/components/tactile_vae.json is not committed"
    from vtbench.omnivta.tactile_vae.table import CI_TOLERANCE, ci_slice
    from vtbench.omnivta.tactile_vae.training import ClipRecipe

    from vtbench.learning.components import get_component

    doc = json.loads(COMMITTED_TABLE.read_text())
    assert doc["ci_slice"], "the table has no slice to re-check"
    for name, committed in doc["ci_slice"].items():
        model, ckpt = load_model(get_component(name).checkpoint)
        assert ckpt.sha256 == committed["sha256"], f"{name}: the table was made by another model"
        recipe = config_from_dict(ClipRecipe, ckpt.configs["clips"])
        got = ci_slice(model, recipe)
        for sensor, scores in committed["scores"].items():
            for metric in ("l2", "cos"):
                assert got[sensor][metric] == pytest.approx(scores[metric], abs=CI_TOLERANCE)
