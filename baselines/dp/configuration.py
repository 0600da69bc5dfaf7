"""DP's configuration: the paper's Diffusion Policy baseline on the wrist camera and proprio.

Sizes were chosen for one CPU thread (``vtbench/learning/README.md``): a ResNet-style image
encoder of width 16 with two stages of one basic block each, so the spatial softmax reads an
11 x 11 feature map of the 84 px crop rather than ResNet-18's 3 x 3 (a 3 px fruit is a fraction
of one 3 x 3 cell). Measured (dp_tactile, held-out x RMSE at steps 1,000 /
1,500 / 2,000): 0.081 / 0.062 / 0.056 with two stages against 0.088 / 0.068 / 0.060 with four,
at 3.0 against 2.3 steps/s and 0.67M against 1.0M parameters. Frames are 96 px cropped to 84 px
(Diffusion Policy's 84-of-96 crop; at 64 px a blueberry is 1-2 px in the first frame, at 96 px
3 px), U-Net (32, 64): two levels suffice for a 6-step chunk, and the FiLM layers of a third
(128) level held 1.2M of 1.9M parameters for a 2.5x slower plan.

The measurements below were made on a pilot grasp set (the standard recipe with 20% of grasp's
slots perturbed, 295 episodes; the standard set now perturbs 25%), with runs of the form
``vtbench train --agent dp_tactile --task grasp --steps 2000 --set train.eval_every=500
--set policy.image.blocks=[1,1,1,1] --out runs/train/ablation`` (and ``--set
train.optim.lr=1e-4 --set train.optim.warmup_steps=500`` for the learning rate); on the standard
set they give comparable, not identical, numbers.

Training: AdamW at lr 1e-3 with 200 warm-up steps and cosine decay (Diffusion Policy's reference
1e-4 / 500 is tuned for hundreds of epochs on a GPU). Measured (dp_tactile, one thread, four
encoder stages): the held-out x RMSE was 0.26 / 0.15 at steps 1,000 / 2,000 with 1e-4 and
0.13 / 0.09 at steps 500 / 1,000 with 1e-3 (data spread 0.038).

Inference: 4 DDIM steps. Measured with ``vtbench train --agent dp_tactile --task grasp
--sweep-inference-steps 2,4,8,16`` on a grasp model after 2,500 steps (machine loaded): held-out
x RMSE 0.067 / 0.053 / 0.053 / 0.054 and plans of 30 / 27 / 57 / 132 ms; 4 steps are as accurate
as 16 and the only count within the 30 ms budget of a 15 Hz plan.
"""

from vtbench.learning.config import ImageEncoderConfig, OptimConfig, UNetConfig
from vtbench.learning.policy import DiffusionPolicyConfig, ObservationConfig
from vtbench.learning.trainer import TrainConfig

POLICY = DiffusionPolicyConfig(
    observation=ObservationConfig(visual_keys=("rgb_wrist",), tactile_keys=()),
    image=ImageEncoderConfig(width=16, blocks=(1, 1), image_size=96, crop=0.875),
    unet=UNetConfig(down_dims=(32, 64)),
)
TRAIN = TrainConfig(steps=6000, optim=OptimConfig(lr=1e-3, warmup_steps=200, total_steps=6000))
INFERENCE_STEPS = 4
