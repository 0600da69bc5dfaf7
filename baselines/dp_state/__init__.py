"""dp_state: Diffusion Policy on the task's observable object state and proprio (a reference).

The image of DP replaced by what a perfect camera would measure of the object (the task's
``observable_fields``); no touch. A privileged reference rung of the ladder, not a method.
"""

from pathlib import Path

from vtbench.baselines.dp_state.configuration import INFERENCE_STEPS, POLICY, TRAIN

from vtbench.learning.agent import DiffusionPolicyAgent


class DPStateAgent(DiffusionPolicyAgent):
    """Diffusion Policy, object state + proprio (checkpoints: baselines/dp_state/checkpoints)."""

    name = "dp_state"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    privileged_reference = True


AGENT = DPStateAgent
