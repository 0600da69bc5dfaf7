"""KineDex's configuration: DP+tactile's observation and networks, the chunk extended by the
wrist force (:class:`vtbench.learning.force.ActionForcePolicy`), and the admittance law that uses
the predicted force at execution.

KineDex (2025) trains a visuo-tactile diffusion policy on kinesthetic demonstrations that jointly
predicts, per step of the chunk, the action and the contact force, and tracks the predicted force
by force control (its paper: 74.4% mean success with force control, 57.7% better than without).
The force here is the wrist wrench's force part (Fx, Fy, Fz in the TCP frame), not the pads'
normal force: on a parallel gripper holding a sponge, a peeler or a knife, the force the task is
about (sponge on the surface, blade on the skin) reaches the hand as the wrench, while the pads'
normal force is the grip, which the width command already sets.

Admittance (a stiffness law on the TCP position, evaluated every control step at 60 Hz): with
``f_hat`` the force the plan predicts for this step (the chunk's force, interpolated to the
control rate like its actions) and ``f`` the measured wrist force, both TCP-frame and following
the wrench's convention (the force the world exerts on the gripper), the commanded position is
offset by ``-(f_hat - f) / stiffness``, each component limited to ``limit_m``. Pressing less than
predicted (``f_z`` above ``f_hat_z``, both negative) moves the TCP further along its approach
axis; pressing more backs it off. The offset replaces the previous step's, so the law adds no
drift of its own. Stiffness 500 N/m (1 N of error moves the TCP by 2 mm) and a 10 mm limit:
the force errors of these tasks are a few newtons, and 10 mm is below every task's geometry that
a wrong offset could break through (a port's depth, a vegetable's radius).
"""

from dataclasses import dataclass

from vtbench.baselines.dp_tactile.configuration import INFERENCE_STEPS as DPT_INFERENCE_STEPS
from vtbench.baselines.dp_tactile.configuration import POLICY as DPT_POLICY
from vtbench.baselines.dp_tactile.configuration import TRAIN as DPT_TRAIN

from vtbench.learning.force import ActionForceConfig


@dataclass(frozen=True)
class AdmittanceConfig:
    stiffness_n_per_m: float = 500.0
    limit_m: float = 0.01


POLICY = ActionForceConfig(policy=DPT_POLICY, force_key="wrench", force_columns=(0, 1, 2))
TRAIN = DPT_TRAIN
INFERENCE_STEPS = DPT_INFERENCE_STEPS
ADMITTANCE = AdmittanceConfig()
