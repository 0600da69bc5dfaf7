"""DP+tactile's configuration: DP plus both pads' marker fields as PCA features.

As RDP's code does, each pad's flattened marker displacements (standardised per channel) are
projected on 15 principal components fitted on the training frames; all 8 tactile frames of the
window enter the condition (8 x 2 x 15 = 240 features beside DP's 192). Everything else is DP's.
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
    ),
    pca=PCAConfig(components=15),
)
TRAIN = DP_TRAIN
INFERENCE_STEPS = DP_INFERENCE_STEPS
