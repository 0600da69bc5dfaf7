"""ForceMimic's configuration (the HybridIL reading of its public code), sized for one CPU core.

Policy: a PointNet (shared MLP 64-128-256, max-pool, linear to 128) over the wrist depth camera's
point cloud in the TCP frame (512 points by farthest-point sampling from a 30 x 30 x 35 cm box
in front of the gripper; its public configuration uses about 1,000: half of them halves the
encoder's cost, which dominates a training step here), plus the TCP pose (proprio), observation
horizon 1, into the core's diffusion head predicting, per step, the action and the 3-D wrist
force (:class:`vtbench.learning.force.ActionForcePolicy`). Prediction horizon 20 actions at
15 Hz, 10 executed before the next plan (40 control steps), 10 DDIM steps: its public settings.

Hybrid force-position control (:class:`HybridConfig`): a chunk whose predicted force magnitude
exceeds the threshold on more than 20% of its steps is executed in hybrid mode: along the
direction ``d`` of the mean predicted force over those steps, the planned motion is replaced by
an admittance law that tracks the predicted force, the TCP moving by ``(f_hat . d - f . d) / D``
per second against ``d`` (damping D = 100 N s/m: 1 N of error moves it 10 mm/s, at most
50 mm/s); orthogonal to ``d`` the planned positions are kept. The forces follow the wrench's
convention (what the world exerts on the gripper, TCP frame), so ``d`` points out of the surface
and pressing less than predicted moves the TCP into it.

Threshold: ForceMimic switches at 6 N on its robot. The families' contact forces span an order
of magnitude (a sponge pressed at a few newtons, a knife at tens), so a fixed 6 N would mean
"strong contact" in one family and "any contact" in another. The threshold is instead set per
family at training time to half the 90th percentile of the demonstrations' wrist-force
magnitude over the steps in contact (above 0.2 N, four times the sensor's noise), recorded in
the checkpoint (``force_threshold_n``).
"""

from dataclasses import dataclass

from vtbench.learning.config import MLPConfig, OptimConfig, PointNetConfig, UNetConfig
from vtbench.learning.force import ActionForceConfig
from vtbench.learning.policy import DiffusionPolicyConfig, ObservationConfig
from vtbench.learning.trainer import TrainConfig
from vtbench.sim.pointcloud import PointCloudConfig


@dataclass(frozen=True)
class HybridConfig:
    threshold_fraction: float = 0.5  # of the family's 90th-percentile contact force
    contact_force_n: float = 0.2  # a step is in contact above this wrist-force magnitude
    share: float = 0.2  # of the chunk's steps above the threshold that switches to hybrid
    damping_n_s_per_m: float = 100.0
    max_speed_m_s: float = 0.05


POLICY = ActionForceConfig(
    policy=DiffusionPolicyConfig(
        observation=ObservationConfig(
            visual_keys=(),
            tactile_keys=(),
            point_cloud_key="point_cloud",
            visual_frames=1,
            tactile_frames=1,
            proprio_samples=1,
        ),
        pointnet=PointNetConfig(channels=(64, 128, 256), out_dim=128),
        cloud=PointCloudConfig(
            points=512,
            sampler="fps",
            frame="tcp",
            box_min=(-0.15, -0.15, -0.05),
            box_max=(0.15, 0.15, 0.30),
        ),
        proprio=MLPConfig(hidden=(64,), out_dim=32),
        unet=UNetConfig(down_dims=(32, 64)),
        chunk=20,
    ),
    force_key="wrench",
    force_columns=(0, 1, 2),
)
TRAIN = TrainConfig(steps=6000, optim=OptimConfig(lr=1e-3, warmup_steps=200, total_steps=6000))
INFERENCE_STEPS = 10
EXECUTED_ACTIONS = 10  # of the 20 predicted, at 15 Hz: a plan every 40 control steps
HYBRID = HybridConfig()
