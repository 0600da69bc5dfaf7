"""dp_tactile_state: DP+tactile on the task's observable object state (a reference rung).

Both pads' PCA tactile features, proprio and the object state a perfect camera would measure
(the task's ``observable_fields``), no image. A privileged reference, not a method.
"""

from pathlib import Path

from vtbench.baselines.dp_tactile_state.configuration import INFERENCE_STEPS, POLICY, TRAIN

from vtbench.learning.agent import DiffusionPolicyAgent


class DPTactileStateAgent(DiffusionPolicyAgent):
    """DP+tactile, object state instead of the image (checkpoints: .../checkpoints/<family>.pt)."""

    name = "dp_tactile_state"
    policy_config = POLICY
    train_config = TRAIN
    inference_steps = INFERENCE_STEPS
    checkpoint_dir = Path(__file__).parent / "checkpoints"
    privileged_reference = True


AGENT = DPTactileStateAgent
