"""DP+tactile: Diffusion Policy with both pads' PCA tactile features (the paper's baseline).

The paper's "DP w/ tactile": the same policy as DP with the tactile window added to the
condition, open-loop chunks and no reactive path; what it gains over DP measures how much a
diffusion policy uses touch as one more input.
"""

from pathlib import Path

from vtbench.baselines.dp_tactile.configuration import INFERENCE_STEPS, POLICY, TRAIN

from vtbench.learning.agent import DiffusionPolicyAgent


class DPTactileAgent(DiffusionPolicyAgent):
    """Diffusion Policy + PCA tactile (checkpoints: baselines/dp_tactile/checkpoints/<family>.pt)."""

    name = "dp_tactile"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"


AGENT = DPTactileAgent
