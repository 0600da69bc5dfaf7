"""VT-Probe-v0: squeeze and lift an indenter block; the smallest complete vtbench task.

It is the template a new family copies (see ``README.md`` beside it): the task (scene, episode,
per-step bookkeeping, pure judgement, statistics) here, the scripted expert in ``expert.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import LIFTED_M, Stages
from vtbench.core.task import GRIPPER_DOWN, Evaluation, Task, TcpStart
from vtbench.sim.held_tool import Collision, yaw_quat

INDENTERS = {
    # name: (geom type, MuJoCo size, mass kg, half height m)
    "box": (mujoco.mjtGeom.mjGEOM_BOX, (0.02, 0.02, 0.02), 0.1, 0.02),
    "cylinder": (mujoco.mjtGeom.mjGEOM_CYLINDER, (0.018, 0.02, 0.0), 0.08, 0.02),
    "sphere": (mujoco.mjtGeom.mjGEOM_SPHERE, (0.02, 0.0, 0.0), 0.06, 0.02),
}

LIFT_HEIGHT_M = 0.03
HOLD_STEPS = 30
PRIVILEGED = PrivilegedLayout.parse("indenter_pos(3) indenter_quat(4) half_height")


@dataclass(frozen=True)
class ProbeConfig:
    indenter: str = "box"
    placement_range_m: float = 0.03

    def __post_init__(self):
        if self.indenter not in INDENTERS:
            raise unknown_name("indenter", self.indenter, INDENTERS)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.1)


@register_task
class ProbeTask(Task):
    """Squeeze an indenter block between the two tactile pads and lift it.

    The probe env exercises every part of the core (embodiment, gripper, both pads, cameras,
    perturbations) on the simplest contact there is; tests and benchmarks use it as the reference.

    **Description.** A rigid indenter (box, cylinder or sphere, ``indenter=``) rests on the table.
    The gripper starts open above it, pointing down.

    **Randomization.** Indenter position uniform in a square of side ``2 * placement_range_m``
    around the workspace centre, yaw uniform in +-0.3 rad.

    **Success.** The indenter's lowest point is at least 3 cm above the table and both pads have
    touched it for 30 consecutive control steps (0.5 s) while lifted. ``progress`` is the lifted
    height over 3 cm (clipped to [0, 1]).

    **Failure.** ``dropped``: it was lifted over 1 cm and then touches the table again with no pad
    contact; ``sensor_damage`` (env rule): normalised deformation over the sensor's limit.

    **Perturbations.** The perturbation body is the indenter (``probe/indenter``).

    **Privileged vector** (8, ``PRIVILEGED``): ``indenter_pos`` (3), ``indenter_quat`` (4),
    ``half_height`` (m).

    | indenter | shape | size (m) | mass (kg) |
    | --- | --- | --- | --- |
    | box | box | half-extents 0.02 | 0.10 |
    | cylinder | upright cylinder | radius 0.018, half-height 0.02 | 0.08 |
    | sphere | sphere | radius 0.02 | 0.06 |
    """

    name = "probe"
    Config = ProbeConfig
    objects: ClassVar[dict] = {k: {"size": v[1], "mass": v[2]} for k, v in INDENTERS.items()}
    train_objects = tuple(INDENTERS)
    eval_objects = tuple(INDENTERS)
    max_episode_steps = 300
    privileged_layout = PRIVILEGED
    # The indenter's pose and size.
    observable_fields = ("indenter_pos", "indenter_quat", "half_height")
    perturbation_body = "probe/indenter"

    def build(self, spec, scene):
        gtype, size, mass, _ = INDENTERS[self.config.indenter]
        body = spec.worldbody.add_body(name="probe/indenter", pos=[0, 0, 0.05])
        body.add_freejoint(name="probe/free")
        body.add_geom(
            name="probe/indenter_geom",
            type=gtype,
            size=list(size),
            mass=mass,
            rgba=[0.8, 0.35, 0.2, 1],
            friction=[1.0, 0.01, 0.0001],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK,
        )

    def bind(self, model, scene):
        self.body = model.body("probe/indenter").id
        self.geom = model.geom("probe/indenter_geom").id
        jnt = model.joint("probe/free").id
        self.qadr = model.jnt_qposadr[jnt]
        self.half_height = INDENTERS[self.config.indenter][3]

    def initial_tcp(self, rng):
        return TcpStart(np.array([0.0, 0.0, 0.14]), GRIPPER_DOWN.copy(), 1.0)

    def initialize_episode(self, model, data, rng, scene):
        r = self.config.placement_range_m
        xy = rng.uniform(-r, r, 2)
        yaw = rng.uniform(-0.3, 0.3)
        a = self.qadr
        data.qpos[a : a + 3] = [xy[0], xy[1], self.half_height + 1e-4]
        data.qpos[a + 3 : a + 7] = yaw_quat(yaw)
        mujoco.mj_forward(model, data)
        self._was_lifted = False
        self._held_steps = 0
        self._max_height = 0.0

    def _bottom(self, data) -> float:
        return float(data.xpos[self.body][2] - self.half_height)

    def after_sensing(self, model, data, scene):
        height = self._bottom(data)
        both = all(p.in_contact and p.contact_body == self.body for p in scene.sensor.pads)
        lifted = height >= LIFT_HEIGHT_M
        self._held_steps = self._held_steps + 1 if (lifted and both) else 0
        if height > 0.01:
            self._was_lifted = True
        self._max_height = max(self._max_height, height)

    def episode_stats(self):
        return {"max_lift_mm": self._max_height * 1e3}

    def evaluate(self, model, data, scene):
        height = self._bottom(data)
        fail = ""
        if self._was_lifted and height < 0.002 and not scene.sensor.in_contact:
            fail = "dropped"
        return Evaluation(
            success=self._held_steps >= HOLD_STEPS,
            fail=fail,
            progress=float(np.clip(height / LIFT_HEIGHT_M, 0.0, 1.0)),
            extra={"height": height},
        )

    def stages(self, model, data, scene, evaluation):
        """Fingertips to the indenter; pads on it; both on it with it off the table."""
        on = [p.in_contact and p.contact_body == self.body for p in scene.sensor.pads]
        tcp = scene.embodiment.tcp_pose(data)[0]
        return Stages(
            reach_m=float(np.linalg.norm(tcp - data.xpos[self.body])),
            touch=sum(on) / len(on),
            grasp=float(all(on) and self._bottom(data) > LIFTED_M),
        )

    def privileged(self, model, data):
        return PRIVILEGED.pack(
            indenter_pos=data.xpos[self.body],
            indenter_quat=data.xquat[self.body],
            half_height=self.half_height,
        )

    def expert(self):
        from .expert import ProbeExpert

        return ProbeExpert()
