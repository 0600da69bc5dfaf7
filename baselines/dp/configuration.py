"""DP's configuration: the paper's Diffusion Policy baseline on the wrist camera and proprio.

Sizes were chosen for one CPU thread (``vtbench/learning/README.md``): a ResNet-style image
encoder of width 16 with one basic block per stage (ResNet-10 layout; two per stage cost 35%
more time per step for no measured gain at this data size), 96 px frames cropped to 84 px
(Diffusion Policy's 84-of-96 crop; at 64 px a blueberry is 1-2 px in the first frame, at 96 px
3 px), U-Net (32, 64): two levels suffice for a 6-step chunk, and the FiLM layers of a third
(128) level held 1.2M of 1.9M parameters for a 2.5x slower plan.
"""

from vtbench.learning.config import ImageEncoderConfig, UNetConfig
from vtbench.learning.policy import DiffusionPolicyConfig, ObservationConfig
from vtbench.learning.trainer import TrainConfig

POLICY = DiffusionPolicyConfig(
    observation=ObservationConfig(visual_keys=("rgb_wrist",), tactile_keys=()),
    image=ImageEncoderConfig(width=16, blocks=(1, 1, 1, 1), image_size=96, crop=0.875),
    unet=UNetConfig(down_dims=(32, 64)),
)
TRAIN = TrainConfig(steps=6000)
