"""DP+tactile's configuration: DP plus both pads' marker fields as PCA features.

As RDP's code does, each pad's flattened marker displacements (standardised per channel) are
projected on 15 principal components fitted on the training frames, for all 8 tactile frames of
the window (8 x 2 x 15 = 240 features). They join the condition through a learned bottleneck: an
MLP (240 -> 64 -> 32) over the whole window (``tactile_bottleneck=32``). Everything else is DP's.

Why the bottleneck (measured on the grasp set with the state-oracle rung, README "The ladder"):
with the 240 raw features beside the 128 of proprio and object state, the policy learned the
fruit's x offset several times slower (held-out x RMSE 0.052 / 0.042 / 0.022 at steps 3,000 /
5,000 / 8,000 against 0.033 / 0.016 / 0.010 without touch; 0.029 on training windows too, so
underfitting, not memorising) and grasped 0 of 40 paper episodes against 14 of 40. Dropping
whole tactile windows in training (p = 0.5) did not help (x 0.029, 1 of 20 tuning episodes);
through the bottleneck x is learned as fast as without touch (0.036 / 0.017 / 0.012) and the
rung grasps 13 of 40 against 14 (McNemar p = 1.0). It costs peel some of what touch gives there:
on the tuning protocol's Peel O and G the raw rung solved 15 of 45 episodes, the bottleneck rung
6 (11 against 2 discordant, p = 0.02), and of all 50 tuning Peel episodes 9 against 23 ended
`gouged`; a bottleneck of 128 (hidden 256) did no better on peel (6 of 50). The committed
``dp_tactile`` checkpoints are trained with it (6,000 steps on the current standard sets).
"""

import dataclasses

from vtbench.baselines.dp.configuration import INFERENCE_STEPS as DP_INFERENCE_STEPS
from vtbench.baselines.dp.configuration import POLICY as DP_POLICY
from vtbench.baselines.dp.configuration import TRAIN as DP_TRAIN

from vtbench.learning.config import PCAConfig
from vtbench.learning.policy import ObservationConfig

POLICY = dataclasses.replace(
    DP_POLICY,
    observation=ObservationConfig(
        visual_keys=("rgb_wrist",),
        tactile_keys=("tactile_left", "tactile_right"),
        tactile_encoder="pca",
        tactile_bottleneck=32,
    ),
    pca=PCAConfig(components=15),
)
TRAIN = DP_TRAIN
INFERENCE_STEPS = DP_INFERENCE_STEPS
