"""RDP: the asymmetric tokenizer (slow codes of an action chunk, decoded per control step with
touch) and the two-stage policy around it."""

import dataclasses

import numpy as np
import pytest
import torch
from vtbench.baselines.rdp import RDPAgent
from vtbench.baselines.rdp.modeling import (
    AsymmetricTokenizer,
    RDPConfig,
    RDPPolicy,
    TokenizerConfig,
)

from tests.learning.test_policy_training import TINY
from vtbench.data.torch_dataset import AT_ACTIONS, WindowDataset
from vtbench.learning.agent import LoadedPolicy, tactile_fit_frames, total_train_seconds
from vtbench.learning.config import MLPConfig, PCAConfig, UNetConfig
from vtbench.learning.policy import DiffusionPolicyConfig, ObservationConfig, ObservationShapes
from vtbench.learning.trainer import TrainConfig, collate

SMALL = TokenizerConfig(latent_dim=4, hidden=16, gru_hidden=16)


def tokenizer(seed: int = 0) -> AsymmetricTokenizer:
    torch.manual_seed(seed)
    return AsymmetricTokenizer(action_dim=7, tactile_dim=6, config=SMALL)


def test_a_chunk_of_24_control_steps_has_6_codes_and_decodes_back_to_24_actions():
    tok = tokenizer()
    actions, tactile = torch.rand(3, 24, 7), torch.rand(3, 24, 6)
    mean, logvar = tok.encode(actions)
    assert mean.shape == logvar.shape == (3, 6, 4)
    recon, hidden = tok.decode(mean, tactile)
    assert recon.shape == (3, 24, 7) and hidden.shape == (1, 3, 16)
    with pytest.raises(ValueError, match="whole number of latent steps"):
        tok.encode(torch.rand(1, 22, 7))
    with pytest.raises(ValueError, match="tactile embeddings cover 20"):
        tok.decode(mean, tactile[:, :20])


def test_stepping_the_decoder_at_run_time_gives_the_chunk_decoding():
    tok = tokenizer().eval()
    codes, tactile = torch.randn(2, 6, 4), torch.randn(2, 24, 6)
    whole, _ = tok.decode(codes, tactile)
    hidden, steps = None, []
    for j in range(24):
        action, hidden = tok.decode_step(codes[:, j // 4], tactile[:, j], hidden)
        steps.append(action)
    torch.testing.assert_close(torch.stack(steps, 1), whole)


def test_only_the_control_steps_from_a_touch_change_on_are_affected():
    """The fast path: touch at step j changes the actions at j and later, never before."""
    tok = tokenizer().eval()
    codes, tactile = torch.randn(1, 6, 4), torch.randn(1, 24, 6)
    pressed = tactile.clone()
    pressed[:, 10] += 2.0
    a, _ = tok.decode(codes, tactile)
    b, _ = tok.decode(codes, pressed)
    assert torch.equal(a[:, :10], b[:, :10])
    assert not torch.allclose(a[:, 10], b[:, 10])


def test_the_decoder_learns_to_react_to_touch_that_the_codes_cannot_carry():
    """A toy chunk whose z action follows the per-step touch: trained, the decoder reads touch
    (removing the tactile input from the decoder would leave this error at the z spread)."""
    gen = torch.Generator().manual_seed(0)
    tok = tokenizer()
    opt = torch.optim.Adam(tok.parameters(), lr=3e-3)

    def batch(n):
        base = torch.rand(n, 1, 7, generator=gen).expand(n, 24, 7).clone() * 2 - 1
        tactile = torch.randn(n, 24, 6, generator=gen)
        base[..., 2] = 0.5 * tactile[..., 0]  # z follows this step's touch, not the chunk
        return {"action": base, "tactile": tactile}

    for _ in range(400):
        loss = tok.loss(batch(32), gen)
        opt.zero_grad()
        loss["loss"].backward()
        opt.step()
    test = batch(64)
    with torch.no_grad():
        mean, _ = tok.encode(test["action"])
        recon, _ = tok.decode(mean, test["tactile"])
        z_error = (recon[..., 2] - test["action"][..., 2]).abs().mean()
        shuffled = test["tactile"][torch.randperm(64, generator=gen)]
        wrong, _ = tok.decode(mean, shuffled)
        z_wrong = (wrong[..., 2] - test["action"][..., 2]).abs().mean()
    assert z_error < 0.1 < z_wrong  # touch, not the code, carries z
    assert set(loss) == {"loss", "l1", "kl"}


def test_rdp_trains_its_tokenizer_then_its_latent_policy_on_control_rate_chunks(probe_dataset):
    """The two stages on the probe set: each trains only its part; the plan decodes with the
    recorded touch, and touch changed at one control step changes the plan from there on."""
    keys = ("tactile_left", "tactile_right")
    config = RDPConfig(
        policy=DiffusionPolicyConfig(
            observation=ObservationConfig(visual_keys=(), tactile_keys=keys),
            pca=PCAConfig(components=3),
            proprio=MLPConfig(hidden=(16,), out_dim=8),
            unet=UNetConfig(down_dims=(16, 32), step_embed_dim=16),
        ),
        tokenizer=SMALL,
    )
    ds = WindowDataset(
        probe_dataset, None, visual_keys=(), action_chunk=24, chunk_hz=60, tactile_at_actions=True
    )
    torch.manual_seed(0)
    rdp = RDPPolicy(config, ObservationShapes())
    rdp.fit(tactile_fit_frames(ds, 0))
    batch = collate(ds, list(range(0, len(ds), max(1, len(ds) // 16))))
    assert batch["action"].shape[1:] == (24, 7)
    gen = torch.Generator().manual_seed(0)
    for stage in ("tokenizer", "policy"):
        rdp.set_stage(stage)
        if stage == "policy":
            rdp.fit_latent_range(batch["action"])
            codes = rdp.codes(batch["action"])
            assert codes.shape[1:] == (6, 4) and codes.abs().max() <= 1 + 1e-5
        loss = rdp.loss(batch, gen)
        loss = loss["loss"] if isinstance(loss, dict) else loss
        loss.backward()
        trained = {"tokenizer": rdp.tokenizer, "policy": rdp.policy.unet}[stage]
        frozen = {"tokenizer": rdp.policy.unet, "policy": rdp.tokenizer}[stage]
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in trained.parameters())
        assert all(p.grad is None for p in frozen.parameters())
        rdp.zero_grad(set_to_none=True)
    rdp.eval()
    one = {k: v[:1] for k, v in batch.items()}
    touched = {**one, f"tactile_left{AT_ACTIONS}": one[f"tactile_left{AT_ACTIONS}"].clone()}
    touched[f"tactile_left{AT_ACTIONS}"][:, 13] += 3.0
    a = rdp.sample(one, torch.Generator().manual_seed(1))
    b = rdp.sample(touched, torch.Generator().manual_seed(1))
    assert a.shape == (1, 24, 7)
    assert torch.equal(a[:, :13], b[:, :13]) and not torch.allclose(a[:, 13], b[:, 13])
    with pytest.raises(ValueError, match="needs tactile_keys"):
        no_touch = dataclasses.replace(
            config.policy, observation=ObservationConfig(visual_keys=(), tactile_keys=())
        )
        RDPPolicy(dataclasses.replace(config, policy=no_touch), ObservationShapes())


# -- the agent: two-stage training, checkpoints, the 15 Hz plan and the 60 Hz decoding ------------

TINY_RDP = RDPConfig(policy=TINY, tokenizer=SMALL)  # the core tests' tiny DP+tactile
TINY_TRAIN = TrainConfig(steps=10, batch_size=8, checkpoint_every=5, eval_every=5, eval_windows=8)


class TinyRDPAgent(RDPAgent):
    name = "tiny_rdp"
    policy_config = TINY_RDP
    train_config = TINY_TRAIN
    tokenizer_train_config = dataclasses.replace(TINY_TRAIN, steps=6)
    checkpoint_dir = None


@pytest.fixture(scope="module")
def trained_rdp(probe_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("rdp_run")
    with pytest.warns(UserWarning, match="no held-out"):
        summary = TinyRDPAgent.train("probe", probe_dataset, out, progress=False)
    return out, summary


def test_rdp_trains_the_tokenizer_then_the_latent_policy_into_one_out(trained_rdp, probe_dataset):
    out, summary = trained_rdp
    assert summary["steps"] == 10 and summary["tokenizer"]["steps"] == 6
    tok = LoadedPolicy(out / "tokenizer" / "model.pt", RDPPolicy)
    final = LoadedPolicy(out / "model.pt", RDPPolicy)
    assert (tok.policy.stage, final.policy.stage) == ("tokenizer", "policy")
    total = tok.checkpoint.extra["train_seconds"] + final.checkpoint.extra["train_seconds"]
    assert total_train_seconds(final.checkpoint.extra) == pytest.approx(total, abs=0.11)
    # Stage 2 never trained the tokenizer: the policy's decoder is stage 1's EMA decoder (to the
    # float16 storage's precision; averaging a constant leaves rounding-level drift).
    for key, value in tok.policy.tokenizer.state_dict().items():
        torch.testing.assert_close(
            final.policy.tokenizer.state_dict()[key], value, rtol=2e-3, atol=1e-4
        )
    assert not torch.equal(final.policy.latent_lo, -torch.ones_like(final.policy.latent_lo))
    # Resuming a finished run trains nothing more and names both stages.
    with pytest.warns(UserWarning, match="no held-out"):
        again = TinyRDPAgent.train("probe", probe_dataset, out, resume=True, progress=False)
    assert again["steps"] == 10 and again["tokenizer"]["steps"] == 6
    with pytest.raises(ValueError, match="names no config section"):
        TinyRDPAgent.train("probe", probe_dataset, out, overrides={"trian.steps": 3})


def test_a_touch_change_between_plans_changes_the_next_action_only(trained_rdp):
    """RDP's claim: the decoder reacts to touch at the control rate. Touch changed at a control
    step that is not a plan step changes that step's action and none before it, with the same
    plans; decoding from the plan-time touch (the mechanism removed) would not."""
    import gymnasium as gym

    from vtbench.agents.protocol import episode_spec

    out, _ = trained_rdp
    env = gym.make("VT-Probe-v0", obs_mode="rgb_tactile", image_size=32)
    obs0, _ = env.reset(seed=3)
    frames = [obs0]
    for _ in range(6):
        obs, *_ = env.step(np.zeros(7, np.float32))
        frames.append(obs)
    env_spec = episode_spec(env)
    env.close()

    def actions(pressed_at=None):
        agent = TinyRDPAgent(checkpoint=out / "model.pt")
        agent.reset(env_spec, 3)
        acts = []
        for t, frame in enumerate(frames):
            if t == pressed_at:
                frame = {**frame, "tactile_left": frame["tactile_left"] + 0.5}
            acts.append(agent.act(frame))
        return np.stack(acts), agent.plans

    plain, plans = actions()
    pressed, plans_pressed = actions(pressed_at=2)
    assert plans == plans_pressed == 2  # plans at steps 0 and 4
    assert np.array_equal(plain[:2], pressed[:2])
    assert not np.allclose(plain[2], pressed[2])
    agent = TinyRDPAgent(checkpoint=out / "tokenizer" / "model.pt")
    agent.reset(env_spec, 0)
    with pytest.raises(ValueError, match="tokenizer stage only"):
        agent.act(frames[0])


def test_an_agent_without_trained_checkpoints_says_how_to_train_them(tmp_path):
    class Untrained(TinyRDPAgent):
        checkpoint_dir = tmp_path / "checkpoints"

    with pytest.raises(FileNotFoundError, match="vtbench train --agent tiny_rdp --task FAMILY"):
        Untrained()
