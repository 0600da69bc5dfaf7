"""The adaptive fusion policy's touch pathway: the LTD encoder's differential representation and
the contact-gated fusion (weights that sum to one per channel, driven by the contact logit)."""

import dataclasses

import pytest
import torch
from vtbench.omnivta.policy.configuration import AFPConfig, FusionConfig, LTDConfig
from vtbench.omnivta.policy.modeling import AdaptiveFusion, AFPPolicy, LTDEncoder

from tests.learning.test_policy_training import TINY
from vtbench.learning.policy import ObservationConfig, ObservationShapes

PADS, C, H, W, K = 2, 8, 9, 5, 6


def latents(b, gen, k=None):
    shape = (b, PADS, C, H, W) if k is None else (b, k, PADS, C, H, W)
    return torch.randn(shape, generator=gen)


def test_ltd_gives_current_predicted_and_their_difference():
    torch.manual_seed(0)
    ltd = LTDEncoder(C, LTDConfig(width=16))
    gen = torch.Generator().manual_seed(0)
    f = ltd(latents(3, gen), latents(3, gen, K))
    assert f.shape == (3, 48)
    f_c, f_p, diff = f.split(16, dim=-1)
    torch.testing.assert_close(diff, f_p - f_c)


def test_ltd_reads_every_predicted_step_and_is_invariant_to_pad_order():
    torch.manual_seed(0)
    ltd = LTDEncoder(C, LTDConfig(width=16)).eval()
    gen = torch.Generator().manual_seed(1)
    cur, pred = latents(2, gen), latents(2, gen, K)
    base = ltd(cur, pred)
    swapped = ltd(cur.flip(1), pred.flip(2))  # pads exchanged: max over pads
    torch.testing.assert_close(base, swapped)
    later = pred.clone()
    later[:, -1] += 3.0  # only the last predicted step changes
    changed = ltd(cur, later)
    assert torch.equal(changed[:, :16], base[:, :16])  # f_c untouched
    assert not torch.allclose(changed[:, 16:32], base[:, 16:32])  # f_p reads it


def test_the_gate_weights_sum_to_one_and_follow_the_contact_logit():
    torch.manual_seed(0)
    fusion = AdaptiveFusion(48, 32, FusionConfig(contact_hidden=16, gate_hidden=16))
    gen = torch.Generator().manual_seed(2)
    f_t, f_v = torch.randn(4, 48, generator=gen), torch.randn(4, 32, generator=gen)
    fused, logit, w_t = fusion(f_t, f_v)
    assert fused.shape == (4, 64) and logit.shape == (4,) and w_t.shape == (4, 32)
    assert ((w_t > 0) & (w_t < 1)).all()
    torch.testing.assert_close(fused[:, :32], (1 - w_t) * f_v)  # W_v = 1 - W_t
    torch.testing.assert_close(fused[:, 32:], w_t * fusion.project(f_t))
    # The gate reads the contact logit: the same f_t with another logit gives other weights.
    other = torch.sigmoid(fusion.gate(torch.cat([logit[:, None] + 5.0, f_t], dim=-1)))
    assert not torch.allclose(other, w_t)


def test_trained_on_contact_labels_the_gate_opens_touch_in_contact():
    """A toy window: contact is on when the predicted latents are strong; the action target is
    the tactile signal in contact and the visual one otherwise. Trained end to end with the
    paper's loss (action + 0.2 BCE), the contact head separates the two and the mean tactile
    weight is higher in contact than out of it (the mechanism of the paper's gating figure)."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(3)
    ltd = LTDEncoder(C, LTDConfig(width=16))
    fusion = AdaptiveFusion(48, 8, FusionConfig(contact_hidden=16, gate_hidden=16))
    head = torch.nn.Linear(16, 1)
    params = [*ltd.parameters(), *fusion.parameters(), *head.parameters()]
    opt = torch.optim.Adam(params, lr=3e-3)

    def batch(n):
        contact = torch.rand(n, generator=gen) < 0.5
        amp = torch.where(contact, 2.0, 0.1)[:, None, None, None, None]
        pred = latents(n, gen, K) * amp[:, None]
        cur = latents(n, gen) * 0.1
        f_v = torch.randn(n, 8, generator=gen)
        touch = pred.mean(dim=(1, 2, 3, 4, 5)) * 10
        target = torch.where(contact, touch, f_v[:, 0])
        return cur, pred, f_v, contact, target

    for _ in range(300):
        cur, pred, f_v, contact, target = batch(64)
        fused, logit, _ = fusion(ltd(cur, pred), f_v)
        loss = ((head(fused)[:, 0] - target) ** 2).mean()
        loss = loss + 0.2 * fusion.contact_loss(logit, contact)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        cur, pred, f_v, contact, _ = batch(256)
        _, logit, w_t = fusion(ltd(cur, pred), f_v)
    accuracy = ((logit > 0) == contact).float().mean()
    assert accuracy > 0.95
    assert w_t[contact].mean() > w_t[~contact].mean() + 0.05


def tiny_afp():
    core = dataclasses.replace(TINY, observation=ObservationConfig(tactile_keys=()))
    config = AFPConfig(
        policy=core, ltd=LTDConfig(width=8), fusion=FusionConfig(contact_hidden=8, gate_hidden=8)
    )
    torch.manual_seed(0)
    return AFPPolicy(config, ObservationShapes(image_size=32))


def afp_batch(b, gen):
    return {
        "rgb_wrist": torch.rand(b, 2, 3, 32, 32, generator=gen),
        "proprio": torch.rand(b, 2, 10, generator=gen) * 2 - 1,
        "tactile_latent": latents(b, gen),
        "predicted_latents": latents(b, gen, K),
        "contact": torch.rand(b, generator=gen) < 0.5,
        "action": torch.rand(b, 6, 7, generator=gen) * 2 - 1,
    }


def test_the_afp_trains_on_action_and_contact_and_predicted_touch_reaches_the_chunk():
    """Both losses reach their parts (the contact head through BCE, the LTD encoder and the
    gate through the action loss), and the sampled chunk depends on the predicted latents:
    remove the prediction's path and it would not."""
    policy = tiny_afp()
    gen = torch.Generator().manual_seed(4)
    batch = afp_batch(4, gen)
    loss = policy.loss(batch, torch.Generator().manual_seed(0))
    assert set(loss) == {"loss", "action", "contact"}
    loss["loss"].backward()
    enc = policy.encoder
    for part in (enc.ltd.predicted, enc.fusion.contact, enc.fusion.gate, enc.fusion.project):
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in part.parameters())
    policy.eval()
    a = policy.sample(batch, torch.Generator().manual_seed(1))
    other = {**batch, "predicted_latents": batch["predicted_latents"] * 3.0}
    b = policy.sample(other, torch.Generator().manual_seed(1))
    assert a.shape == (4, 6, 7) and not torch.allclose(a, b)
    assert enc.last_tactile_weight.shape == (4, enc.fusion.project.out_features)


def test_the_representation_ablations_keep_the_width_and_read_what_they_say():
    """The paper's tactile-representation rows: current only (no prediction reaches f_t),
    direct concatenation of current and predicted features, and the LTD; all the same width."""
    gen = torch.Generator().manual_seed(5)
    cur, pred = latents(2, gen), latents(2, gen, K)
    other = pred * 2.0 + 1.0
    for representation, reads_prediction in (("current", False), ("concat", True), ("ltd", True)):
        torch.manual_seed(0)
        ltd = LTDEncoder(C, LTDConfig(width=16, representation=representation))
        assert ltd(cur, pred).shape == (2, 48)
        assert torch.equal(ltd(cur, pred), ltd(cur, other)) != reads_prediction
    with pytest.raises(ValueError, match="valid: ltd, concat, current"):
        LTDEncoder(C, LTDConfig(representation="sum"))


def test_without_gating_the_fusion_is_a_plain_concatenation():
    torch.manual_seed(0)
    fusion = AdaptiveFusion(48, 32, FusionConfig(contact_hidden=16, gate_hidden=16, gating=False))
    gen = torch.Generator().manual_seed(6)
    f_t, f_v = torch.randn(3, 48, generator=gen), torch.randn(3, 32, generator=gen)
    fused, logit, w_t = fusion(f_t, f_v)
    torch.testing.assert_close(fused, torch.cat([f_v, fusion.project(f_t)], dim=-1))
    assert logit.shape == (3,) and torch.equal(w_t, torch.full_like(f_v, 0.5))


def test_each_predicted_latent_stands_for_exactly_four_control_steps():
    from vtbench.omnivta.policy.reflex import latent_index

    steps = [latent_index(j, K) for j in range(4 * K)]
    assert [steps.count(k) for k in range(K)] == [4] * K
    assert steps == sorted(steps) and latent_index(4 * K + 3, K) == K - 1  # held past the end


def test_the_reflex_learns_to_answer_departures_from_the_prediction_only():
    """A toy set: normal-contact samples touch as predicted (target zero); abnormal ones depart
    from the prediction and the target is a correction proportional to the departure. Trained
    with the RLTC's loss, its output stays near zero on normal samples and follows the
    correction where the observed latent departs from the predicted one."""
    from vtbench.omnivta.policy.configuration import RLTCConfig
    from vtbench.omnivta.policy.reflex import RLTC

    torch.manual_seed(0)
    reflex = RLTC(C, RLTCConfig(ltd=LTDConfig(width=16), hidden=(64, 64)))
    gen = torch.Generator().manual_seed(7)
    opt = torch.optim.Adam(reflex.parameters(), lr=3e-3)

    def batch(n):
        expected = latents(n, gen)
        abnormal = torch.rand(n, generator=gen) < 0.5
        push = torch.randn(n, generator=gen) * abnormal
        current = expected + push[:, None, None, None, None] + 0.02 * latents(n, gen)
        target = torch.zeros(n, 7)
        target[:, 2] = -0.5 * push  # e.g. back off along z by the excess
        past = torch.zeros(n, reflex.config.history, 7)
        return current, expected, past, target, abnormal

    for _ in range(400):
        current, expected, past, target, _ = batch(64)
        loss = ((reflex(current, expected, past) - target) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        current, expected, past, target, abnormal = batch(512)
        out = reflex(current, expected, past)
    scale = target[abnormal, 2].abs().mean()
    assert out[~abnormal].abs().mean() < 0.15 * scale
    assert (out[abnormal, 2] - target[abnormal, 2]).abs().mean() < 0.35 * scale
