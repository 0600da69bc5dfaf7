"""dp_tactile_state's configuration: DP+tactile with the image replaced by the observable state.

The ladder's rung with touch: dp_state's object state and proprio plus DP+tactile's tactile
window (15 PCA components per pad and frame). Beside dp_state it measures what touch adds when
the object is perceived perfectly; beside dp_tactile, what the image pathway loses.
"""

import dataclasses

from vtbench.baselines.dp_state.configuration import INFERENCE_STEPS, TRAIN
from vtbench.baselines.dp_tactile.configuration import POLICY as DP_TACTILE_POLICY

POLICY = dataclasses.replace(
    DP_TACTILE_POLICY,
    observation=dataclasses.replace(
        DP_TACTILE_POLICY.observation, visual_keys=(), object_state=True
    ),
)
__all__ = ["INFERENCE_STEPS", "POLICY", "TRAIN"]
