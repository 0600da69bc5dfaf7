"""VT-Grasp-v0: lift a fragile fruit and hold it without crushing it or letting it slip."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.registry import register_task
from vtbench.core.reward import LIFTED_M, SUCCESS_BONUS, Stages
from vtbench.core.task import GRIPPER_DOWN, Evaluation, Task, TcpStart
from vtbench.sim.held_tool import Collision, yaw_quat

PRIVILEGED = PrivilegedLayout.parse(
    "fruit_pos(3) fruit_quat(4) semi_axes(3) mass friction crush_force"
)


@dataclass(frozen=True)
class Fruit:
    """One fruit: collision shape, mass and the contact properties the grasp depends on.

    ``semi_axes`` are the ellipsoid's half-lengths in the fruit frame: x the long axis (lying on the
    table), y across it, z vertical; a sphere has three equal values. ``friction`` is the Coulomb
    coefficient of the gel pad on the skin, ``stiffness_n_m`` the normal contact stiffness of the
    flesh in series with the gel (N/m), ``crush_force_n`` the grip force that damages the fruit.
    """

    shape: str  # "sphere" or "ellipsoid"
    semi_axes: tuple[float, float, float]
    mass_kg: float
    friction: float
    crush_force_n: float
    stiffness_n_m: float
    rgba: tuple[float, float, float, float]
    crushed_rgba: tuple[float, float, float, float]
    trim: str  # decorative, non-colliding part: "none", "calyx" or "stem"

    @property
    def slip_force_n(self) -> float:
        """Smallest grip force per pad that holds the fruit's weight by friction: m g / (2 mu)."""
        return self.mass_kg * 9.81 / (2.0 * self.friction)


# Sizes, masses, firmness and damage forces: see README.md ("Where the numbers come from").
FRUITS: dict[str, Fruit] = {
    "blueberry": Fruit(
        shape="sphere",
        semi_axes=(0.006, 0.006, 0.006),
        mass_kg=0.0012,
        friction=0.55,
        crush_force_n=1.6,
        stiffness_n_m=2000.0,
        rgba=(0.22, 0.26, 0.55, 1.0),
        crushed_rgba=(0.30, 0.08, 0.30, 1.0),
        trim="none",
    ),
    "strawberry": Fruit(
        shape="ellipsoid",
        semi_axes=(0.016, 0.0125, 0.0125),
        mass_kg=0.012,
        friction=0.9,
        crush_force_n=2.0,
        stiffness_n_m=1500.0,
        rgba=(0.85, 0.1, 0.12, 1.0),
        crushed_rgba=(0.45, 0.05, 0.06, 1.0),
        trim="calyx",
    ),
    "grape": Fruit(
        shape="ellipsoid",
        semi_axes=(0.011, 0.009, 0.009),
        mass_kg=0.004,
        friction=0.45,
        crush_force_n=2.5,
        stiffness_n_m=2000.0,
        rgba=(0.55, 0.75, 0.3, 1.0),
        crushed_rgba=(0.35, 0.42, 0.15, 1.0),
        trim="none",
    ),
    "cherry": Fruit(
        shape="sphere",
        semi_axes=(0.011, 0.011, 0.011),
        mass_kg=0.006,
        friction=0.5,
        crush_force_n=3.0,
        stiffness_n_m=2500.0,
        rgba=(0.55, 0.02, 0.08, 1.0),
        crushed_rgba=(0.28, 0.0, 0.04, 1.0),
        trim="stem",
    ),
    "cherry_tomato": Fruit(
        shape="sphere",
        semi_axes=(0.0125, 0.0125, 0.0125),
        mass_kg=0.0085,
        friction=0.55,
        crush_force_n=3.5,
        stiffness_n_m=3000.0,
        rgba=(0.9, 0.2, 0.1, 1.0),
        crushed_rgba=(0.5, 0.12, 0.05, 1.0),
        trim="calyx",
    ),
}

TRAIN_FRUITS = ("blueberry", "strawberry", "grape", "cherry", "cherry_tomato")
EVAL_FRUITS = ("blueberry", "strawberry", "grape", "cherry_tomato")

LIFT_HEIGHT_M = 0.05  # success: fruit centre raised this far above where it rested
HOLD_S = 1.0  # ... and held there for this long
CRUSH_FILTER_STEPS = 3  # grip force must exceed the crush force this many control steps in a row
SLIP_LIMIT_M = 0.005  # fruit sliding this far down the pads while gripped = slipped out
DROP_LIFT_M = 0.003  # once lifted this far, losing both pads ...
DROP_STEPS = 3  # ... for this many control steps = dropped
IMPEDANCE = 0.98  # constant solimp impedance of the fruit contacts
DAMPING_RATIO = 1.0


@dataclass(frozen=True)
class GraspConfig:
    object: str = "blueberry"
    placement_range_m: float = 0.03
    yaw_range_rad: float = float(np.pi)

    def __post_init__(self):
        if self.object not in FRUITS:
            raise unknown_name("object", self.object, FRUITS)
        check_range("placement_range_m", self.placement_range_m, 0.0, 0.1)
        check_range("yaw_range_rad", self.yaw_range_rad, 0.0, float(np.pi))


def contact_solref(fruit: Fruit) -> list[float]:
    """Negative solref (-k, -b) giving the fruit's contacts about ``stiffness_n_m`` N/m.

    MuJoCo's direct stiffness is an acceleration per metre of penetration; at impedance d the
    static contact force is about k m d^2 / (1 - d) per metre for a contact of effective mass m (the
    fruit, much lighter than a finger), so k is scaled by the fruit's mass.
    """
    d = IMPEDANCE
    k = fruit.stiffness_n_m * (1.0 - d) / (d * d * fruit.mass_kg)
    b = 2.0 * DAMPING_RATIO * np.sqrt(k)
    return [-float(k), -float(b)]


@register_task
class GraspTask(Task):
    """Pick a fragile fruit off the table and hold it up without crushing it or letting it slip.

    The grasp family of the paper ("precise normal force control to safely handle fragile items"):
    the tactile signal that matters is the normal force on the two pads, which must stay inside a
    band whose floor is the slip limit m g / (2 mu) and whose ceiling is the fruit's crush force.

    **Description.** One fruit (``object=``) rests on the table. The gripper starts open, pointing
    down, 12 cm above the workspace centre, holding nothing. Lift the fruit 5 cm and hold it for
    1 s. The fruit's contacts use its own friction and stiffness (its geom has contact priority over
    the pads), so the same squeeze means different forces, contact patches and slip margins per
    fruit. Collision shapes are primitives the tactile sensor sees analytically: spheres (blueberry,
    cherry, cherry tomato) and ellipsoids lying on their side (strawberry, grape); calyx and stem
    are decorative, non-colliding geoms.

    **Randomization.** Fruit position uniform in a square of side ``2 * placement_range_m``
    (default 3 cm either way) around the workspace centre; yaw uniform in
    ``[-yaw_range_rad, yaw_range_rad]`` (default a full turn; it matters for the ellipsoids).

    **Success.** The fruit's centre is at least 5 cm above where it rested, both pads touch it, for
    60 consecutive control steps (1 s), and no failure occurred. ``progress`` =
    lift fraction x (0.5 + 0.5 x hold fraction): lift fraction = height / 5 cm and hold fraction =
    held steps / 60, both clipped to [0, 1], so a lift without a hold is worth at most 0.5.

    **Failure.**
    ``crushed``: the grip force (the larger of the two pads' measured normal forces on the fruit,
    ``scene.sensor.pads[i].normal_force``) exceeds the fruit's crush force for 3 consecutive control
    steps (50 ms; a guard against one-step solver spikes, although none were seen even when slamming
    the fingers shut). The fruit is then visibly damaged: it turns into a flattened, darker blob
    squashed along the squeeze axis (``model.geom_size`` / ``geom_rgba`` of a twin geom), restored
    at the next reset.
    ``slipped``: while gripped (both pads touched it, at least one still does), the fruit slides
    more than 5 mm down the pads (its height relative to the TCP falls 5 mm below its highest value
    since the grip began): a grip too weak to carry the fruit as the gripper rises.
    ``dropped``: after being lifted more than 3 mm, the fruit touches neither pad for 3 steps.
    ``sensor_damage`` (env rule): normalised gel deformation over the sensor's limit.

    **Perturbations.** The family has only the O protocol (no G or P setting in the paper). The
    perturbation body is the fruit (``grasp/fruit``) for custom robustness checks.

    **Privileged vector** (13, ``PRIVILEGED``): ``fruit_pos`` (3), ``fruit_quat`` (4),
    ``semi_axes`` (3, fruit frame: x long axis, z vertical), ``mass`` (kg), ``friction``
    coefficient, ``crush_force`` (N).

    Objects (stiffness in N/mm; slip limit m g / (2 mu) in N):

    | fruit | shape | semi-axes (mm) | mass (g) | friction | crush (N) | stiffness | slip limit |
    | --- | --- | --- | --- | --- | --- | --- | --- |
    | blueberry | sphere | 6 | 1.2 | 0.55 | 1.6 | 2.0 | 0.011 |
    | strawberry | ellipsoid, on its side | 16 x 12.5 x 12.5 | 12 | 0.90 | 2.0 | 1.5 | 0.065 |
    | grape | ellipsoid, on its side | 11 x 9 x 9 | 4 | 0.45 | 2.5 | 2.0 | 0.044 |
    | cherry | sphere (+ stem) | 11 | 6 | 0.50 | 3.0 | 2.5 | 0.059 |
    | cherry tomato | sphere (+ calyx) | 12.5 | 8.5 | 0.55 | 3.5 | 3.0 | 0.076 |

    Training objects: all five; evaluation objects: blueberry, strawberry, grape, cherry tomato.
    """

    name = "grasp"
    Config = GraspConfig
    objects = FRUITS
    train_objects = TRAIN_FRUITS
    eval_objects = EVAL_FRUITS
    max_episode_steps = 420
    privileged_layout = PRIVILEGED
    # The fruit's pose and size; not mass, friction or crush force.
    observable_fields = ("fruit_pos", "fruit_quat", "semi_axes")
    perturbation_body = "grasp/fruit"

    # -- scene -----------------------------------------------------------------------------------
    def build(self, spec, scene):
        fruit = FRUITS[self.config.object]
        self.fruit = fruit
        a, b, c = fruit.semi_axes
        body = spec.worldbody.add_body(name="grasp/fruit", pos=[0, 0, c])
        body.add_freejoint(name="grasp/free")
        sphere = fruit.shape == "sphere"
        gtype = mujoco.mjtGeom.mjGEOM_SPHERE if sphere else mujoco.mjtGeom.mjGEOM_ELLIPSOID
        body.add_geom(
            name="grasp/fruit_geom",
            type=gtype,
            size=[a, 0, 0] if sphere else [a, b, c],
            mass=fruit.mass_kg,
            rgba=list(fruit.rgba),
            friction=[fruit.friction, 0.002, 0.0001],
            condim=4,
            priority=2,  # the fruit's contact parameters win over the pad's (priority 1)
            solref=contact_solref(fruit),
            solimp=[IMPEDANCE, IMPEDANCE, 0.001, 0.5, 2.0],
            contype=Collision.OBJECT,
            conaffinity=Collision.OBJECT | Collision.PAD | Collision.LINK,
        )
        # The crushed look: a flattened, darker twin, invisible until the fruit is crushed.
        body.add_geom(
            name="grasp/crushed_geom",
            type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            size=[a, b, c],
            mass=0,
            rgba=[*fruit.crushed_rgba[:3], 0.0],
            contype=0,
            conaffinity=0,
        )
        green = [0.2, 0.5, 0.15, 1.0]
        if fruit.trim == "calyx":
            body.add_geom(
                name="grasp/calyx",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[0.55 * b, 0.0012, 0],
                # on top of a sphere; at the wide end of a fruit lying on its side
                pos=[0, 0, 0.93 * c] if sphere else [0.93 * a, 0, 0],
                quat=[1, 0, 0, 0] if sphere else [0.7071068, 0, 0.7071068, 0],
                mass=0,
                rgba=green,
                contype=0,
                conaffinity=0,
            )
        elif fruit.trim == "stem":
            body.add_geom(
                name="grasp/stem",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[0.0007, 0.012, 0],
                pos=[0.004, 0, c + 0.011],
                quat=[0.9848, 0, 0.1736, 0],
                mass=0,
                rgba=[0.35, 0.45, 0.15, 1.0],
                contype=0,
                conaffinity=0,
            )

    def bind(self, model, scene):
        self.body = model.body("grasp/fruit").id
        self.geom = model.geom("grasp/fruit_geom").id
        self.crushed_geom = model.geom("grasp/crushed_geom").id
        self.qadr = model.jnt_qposadr[model.joint("grasp/free").id]
        self._pristine = {
            "rgba": model.geom_rgba[[self.geom, self.crushed_geom]].copy(),
            "size": model.geom_size[self.crushed_geom].copy(),
            "quat": model.geom_quat[self.crushed_geom].copy(),
        }
        self.hold_steps = max(1, round(HOLD_S / scene.control_dt))

    # -- episode ---------------------------------------------------------------------------------
    def initial_tcp(self, rng):
        return TcpStart(np.array([0.0, 0.0, 0.12]), GRIPPER_DOWN.copy(), 1.0)

    def initialize_episode(self, model, data, rng, scene):
        ids = [self.geom, self.crushed_geom]
        model.geom_rgba[ids] = self._pristine["rgba"]
        model.geom_size[self.crushed_geom] = self._pristine["size"]
        model.geom_quat[self.crushed_geom] = self._pristine["quat"]
        r = self.config.placement_range_m
        xy = rng.uniform(-r, r, 2)
        yaw = rng.uniform(-self.config.yaw_range_rad, self.config.yaw_range_rad)
        a = self.qadr
        data.qpos[a : a + 3] = [xy[0], xy[1], self.fruit.semi_axes[2] + 2e-4]
        data.qpos[a + 3 : a + 7] = yaw_quat(yaw)
        mujoco.mj_forward(model, data)
        self._rest_z = None
        self._force_hist = np.zeros(CRUSH_FILTER_STEPS)
        self._held = 0
        self._gripped = False
        self._rel_max = -np.inf
        self._apart = 0  # steps since both pads last touched the fruit
        self._free = 0  # steps since any pad last touched it
        self._was_lifted = False
        self._max_slip = 0.0
        self._fail = ""
        self.grip_force = 0.0
        self.peak_grip_force = 0.0

    # -- judging ---------------------------------------------------------------------------------
    def _pad_forces(self, scene) -> np.ndarray:
        return np.array(
            [p.normal_force if p.contact_body == self.body else 0.0 for p in scene.sensor.pads]
        )

    def _heights(self, data, scene) -> tuple[float, float]:
        """(lift of the fruit above its rest height, fruit height relative to the TCP), m."""
        z = float(data.xpos[self.body][2])
        return z - self._rest_z, z - float(scene.embodiment.tcp_pose(data)[0][2])

    def after_sensing(self, model, data, scene):
        if self._rest_z is None:  # at reset, after the env's settle steps
            self._rest_z = float(data.xpos[self.body][2])
        height, rel = self._heights(data, scene)
        forces = self._pad_forces(scene)
        both = bool(np.all(forces > 0.0))
        touching = bool(np.any(forces > 0.0))
        grip = float(forces.max())
        self.grip_force = grip
        self.peak_grip_force = max(self.peak_grip_force, grip)
        self._force_hist = np.roll(self._force_hist, 1)
        self._force_hist[0] = grip
        self._free = 0 if touching else self._free + 1
        if both:
            self._apart = 0
            if not self._gripped:
                self._gripped = True
                self._rel_max = rel
            self._rel_max = max(self._rel_max, rel)
            if height > DROP_LIFT_M:
                self._was_lifted = True
        else:
            self._apart += 1
            if self._apart >= 5:
                self._gripped = False
        fail = self._fail
        if not fail:
            if self._force_hist.min() > self.fruit.crush_force_n:
                fail = "crushed"
                self._crush(model, data, scene)
            elif self._gripped and touching and self._rel_max - rel > SLIP_LIMIT_M:
                fail = "slipped"
            elif self._was_lifted and self._free >= DROP_STEPS:
                fail = "dropped"
            self._fail = fail
        lifted = height >= LIFT_HEIGHT_M
        self._held = self._held + 1 if (lifted and both and not fail) else 0
        if self._gripped:
            self._max_slip = max(self._max_slip, self._rel_max - rel)

    def episode_stats(self):
        return {
            "peak_grip_over_crush": self.peak_grip_force / self.fruit.crush_force_n,
            "max_slip_mm": self._max_slip * 1e3,
        }

    def evaluate(self, model, data, scene):
        height, rel = self._heights(data, scene)
        fail = self._fail
        lift_frac = float(np.clip(height / LIFT_HEIGHT_M, 0.0, 1.0))
        hold_frac = min(1.0, self._held / self.hold_steps)
        return Evaluation(
            success=self._held >= self.hold_steps and not fail,
            fail=fail,
            progress=lift_frac * (0.5 + 0.5 * hold_frac),
            extra={
                "height": height,
                "grip_force": self.grip_force,
                "crush_force": self.fruit.crush_force_n,
                "slip": float(self._rel_max - rel) if self._gripped else 0.0,
            },
        )

    def _crush(self, model, data, scene) -> None:
        """Makes the damage visible: the fruit turns into a flattened, darker blob."""
        normal = data.site_xmat[scene.sensor.pads[0].site].reshape(3, 3)[:, 2]
        rot = data.xmat[self.body].reshape(3, 3)
        axis = rot.T @ normal  # squeeze axis in the fruit frame
        z = np.array([0.0, 0.0, 1.0])
        quat = np.zeros(4)
        v = np.cross(z, axis)
        s, cth = float(np.linalg.norm(v)), float(np.dot(z, axis))
        if s < 1e-9:
            quat[:] = [1, 0, 0, 0]
        else:
            mujoco.mju_axisAngle2Quat(quat, v / s, float(np.arctan2(s, cth)))
        r = float(np.mean(self.fruit.semi_axes))
        # Re-oriented at run time, so its frame must no longer be taken for the body's (mj_setConst
        # at reset recomputes the flag from the pristine, identity pose).
        model.geom_sameframe[self.crushed_geom] = 0
        model.geom_quat[self.crushed_geom] = quat
        model.geom_size[self.crushed_geom] = [1.3 * r, 1.3 * r, 0.4 * r]
        model.geom_rgba[self.geom, 3] = 0.0
        model.geom_rgba[self.crushed_geom, 3] = 1.0
        # Pose it now so a render of this very state shows it (kinematics ran before the step).
        local = np.zeros(9)
        mujoco.mju_quat2Mat(local, quat)
        data.geom_xmat[self.crushed_geom] = (rot @ local.reshape(3, 3)).ravel()
        data.geom_xpos[self.crushed_geom] = data.xpos[self.body]

    def stages(self, model, data, scene, evaluation):
        """Fingertips to the fruit; pads on it; both on it with it off the table."""
        forces = self._pad_forces(scene)
        height, _ = self._heights(data, scene)
        tcp = scene.embodiment.tcp_pose(data)[0]
        return Stages(
            reach_m=float(np.linalg.norm(tcp - data.xpos[self.body])),
            touch=float(np.mean(forces > 0.0)),
            grasp=float(np.all(forces > 0.0) and height > LIFTED_M),
        )

    def reward(self, model, data, scene, evaluation):
        over = max(0.0, self.grip_force / self.fruit.crush_force_n - 0.7)
        return {"success": SUCCESS_BONUS * float(evaluation.success), "over_squeeze": -over}

    def privileged(self, model, data):
        f = self.fruit
        return PRIVILEGED.pack(
            fruit_pos=data.xpos[self.body],
            fruit_quat=data.xquat[self.body],
            semi_axes=f.semi_axes,
            mass=f.mass_kg,
            friction=f.friction,
            crush_force=f.crush_force_n,
        )

    def expert(self):
        from vtbench.tasks.grasp.expert import GraspExpert

        return GraspExpert()
