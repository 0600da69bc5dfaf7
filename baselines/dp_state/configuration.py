"""dp_state's configuration: DP with the wrist image replaced by the task's observable state.

The state-oracle rung of the ladder: everything of DP's but the camera, and in its place the
fields of the privileged vector that the task declares a camera could measure
(``Task.observable_fields``: object and tool poses and geometry; never mass, friction,
strength, progress or the expert's bookkeeping), two samples at the proprio steps, each through
its own MLP. What it scores beside DP says how much of DP's gap is perceiving the object; what
it scores beside the expert, how much is imitating it. A privileged reference, like the expert:
it reads state no real robot has.

8,000 steps (no image encoder: a step costs a fraction of DP's), otherwise DP's training.
"""

import dataclasses

from vtbench.baselines.dp.configuration import INFERENCE_STEPS as DP_INFERENCE_STEPS
from vtbench.baselines.dp.configuration import POLICY as DP_POLICY
from vtbench.baselines.dp.configuration import TRAIN as DP_TRAIN

from vtbench.learning.policy import ObservationConfig

STEPS = 8000
POLICY = dataclasses.replace(
    DP_POLICY,
    observation=ObservationConfig(visual_keys=(), tactile_keys=(), object_state=True),
)
TRAIN = dataclasses.replace(
    DP_TRAIN, steps=STEPS, optim=dataclasses.replace(DP_TRAIN.optim, total_steps=STEPS)
)
INFERENCE_STEPS = DP_INFERENCE_STEPS
