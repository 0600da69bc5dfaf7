"""The adaptive fusion policy's settings (frozen, saved in its checkpoints).

Section 4.3 of the paper: the Latent Tactile Differential encoder over the TactileVAE's current
latent map and the world model's predicted latents, a contact-probability head (BCE, weight
``contact_weight`` = the paper's lambda_ct), a gate of two fully connected layers giving per-channel
weights W_t + W_v = 1 for the projected tactile feature and the visual feature, and the core's
diffusion head with FiLM on concat(f_vt, proprio). Widths are sized for one CPU core.
"""

from __future__ import annotations

from dataclasses import dataclass

from vtbench.baselines.dp.configuration import INFERENCE_STEPS as DP_INFERENCE_STEPS
from vtbench.baselines.dp.configuration import POLICY as DP_POLICY
from vtbench.baselines.dp.configuration import TRAIN as DP_TRAIN

from vtbench.learning.config import OptimConfig
from vtbench.learning.policy import DiffusionPolicyConfig
from vtbench.learning.trainer import TrainConfig


@dataclass(frozen=True)
class LTDConfig:
    """``representation``: the paper's AFP ablation of the tactile representation, ``"ltd"``
    (f_t = concat(f_c, f_p, f_p - f_c)), ``"concat"`` (concat(f_c, f_p) projected linearly to
    the same width) or ``"current"`` (f_c alone, projected likewise: no prediction)."""

    width: int = 64  # channels of f_c and f_p (f_t has 3 x width)
    temporal_kernel: int = 3  # the 1-D conv over the predicted steps
    representation: str = "ltd"


@dataclass(frozen=True)
class FusionConfig:
    """``gating=False`` is the paper's ablation "direct concatenation": f_vt = concat(f_v,
    proj(f_t)), no weights (the contact head is still trained)."""

    contact_hidden: int = 64  # the contact MLP's hidden width
    gate_hidden: int = 64  # the gate's first fully connected layer
    contact_weight: float = 0.2  # lambda_ct
    gating: bool = True


@dataclass(frozen=True)
class TouchConfig:
    """Where the AFP's touch comes from (``touch.py``).

    ``predictor``: the component that predicts the future latents, ``world_model_mse`` (the
    world model's network trained by regression) or ``world_model`` (the diffusion VTWM). The
    regression one is the default: in the prediction table it is closer to the recorded future
    than the VTWM in five of the six families (e.g. wipe 0.038 against 0.090 mm averaged over
    the 24 frames) and one forward pass costs 8 ms against 37 ms for 4 DDIM steps on one core,
    which alone would spend most of the 60 ms plan budget. ``prediction_steps``: how many of the
    predicted latent steps the LTD reads (the AFP ablation's prediction length, 1..6)."""

    predictor: str = "world_model_mse"
    prediction_steps: int = 6
    ddim_steps: int = 4  # the VTWM's, when it is the predictor


ZERO_TARGETS = ("in_band", "contact", "all")


@dataclass(frozen=True)
class RLTCConfig:
    """The reflexive latent tactile controller (``reflex.py``; the paper's section 4.4).

    ``history``: the past executed actions it reads (h, as TCP-frame deltas); ``hidden``: the
    MLP's two hidden widths (three layers with the output); ``scale``: the final action is the
    slow action plus ``scale`` times the residual. ``normal_per_recovery``: normal samples
    (target zero) drawn per recovery sample of the training set. ``zero_targets``: which steps
    are normal: ``"contact"`` in-band contact steps, the paper's "normal-contact samples";
    ``"in_band"`` every step neither recovering nor out of the family's band (the free motion
    before and after the interaction window too); ``"all"`` every step that is not recovering
    (out-of-band transients of unperturbed operation, such as the load ramp at first contact,
    too). With the paper's rule the reflex never sees free motion in training and acts there:
    on wipe it pushes the approach by up to 0.1 of a full step, while on peel that push is what
    brings the blade to the skin; measured on the tuning protocol (README, OmniVTA), the paper's
    rule stays the default."""

    ltd: LTDConfig = LTDConfig(width=32)
    history: int = 4
    hidden: tuple[int, ...] = (128, 128)
    scale: float = 1.0
    normal_per_recovery: int = 3
    zero_targets: str = "contact"

    def __post_init__(self):
        if self.zero_targets not in ZERO_TARGETS:
            raise ValueError(
                f"zero_targets must be one of {ZERO_TARGETS}, got {self.zero_targets!r}"
            )


@dataclass(frozen=True)
class AFPConfig:
    """The whole slow policy: DP's image encoder, proprio MLP, U-Net and diffusion (``policy``,
    its observation the wrist camera and proprio: the touch arrives as latents), the LTD encoder
    and the fusion. ``latent_channels``: the TactileVAE's latent channels."""

    policy: DiffusionPolicyConfig = DP_POLICY
    ltd: LTDConfig = LTDConfig()
    fusion: FusionConfig = FusionConfig()
    touch: TouchConfig = TouchConfig()
    reflex: RLTCConfig = RLTCConfig()
    latent_channels: int = 8

    @property
    def chunk(self) -> int:
        return self.policy.chunk

    @property
    def observation(self):
        return self.policy.observation


# The slow policy is DP's network with the touch pathway added; it trains with DP's recipe.
AFP = AFPConfig()
TRAIN = DP_TRAIN
INFERENCE_STEPS = DP_INFERENCE_STEPS
# Per-family settings chosen on the tuning protocol (docs/protocols/tuning.json; README, OmniVTA).
# Wipe: with the paper's zero-target rule the reflex fires through the approach and at first
# contact (tuning Wipe O 0 of 20 at scale 1, 4 of 20 at 0.25, against 10 of 20 for the AFP
# alone); zero targets over free motion too and a quarter of the residual give 11 of 20.
FAMILY_SETTINGS = {
    "wipe": {"policy.reflex.zero_targets": "in_band", "policy.reflex.scale": 0.25},
}
# The RLTC's stage: a 0.05M-parameter MLP on a few thousand samples.
REFLEX_TRAIN = TrainConfig(
    steps=3000,
    batch_size=64,
    eval_every=500,
    eval_windows=256,
    optim=OptimConfig(lr=1e-3, warmup_steps=100, total_steps=3000),
)
