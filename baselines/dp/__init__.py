"""DP: Diffusion Policy on the wrist camera and proprioception (the paper's vision-only baseline).

Open-loop chunks of 6 actions at 15 Hz from 2 wrist frames and 2 proprio samples; no touch.
Everything but the configuration is the learning core's
(:class:`vtbench.learning.agent.DiffusionPolicyAgent`).
"""

from pathlib import Path

from vtbench.baselines.dp.configuration import INFERENCE_STEPS, POLICY, TRAIN

from vtbench.learning.agent import DiffusionPolicyAgent


class DPAgent(DiffusionPolicyAgent):
    """Diffusion Policy, wrist RGB + proprio (checkpoints: baselines/dp/checkpoints/<family>.pt)."""

    name = "dp"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"


AGENT = DPAgent
