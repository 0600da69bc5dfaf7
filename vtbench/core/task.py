"""The Task base class: what one task family adds to the shared step loop.

A task is composed into ``VTEnv``, not inherited from it (dm_control's task/arena split). It adds its
props to the scene, places them at reset, and judges the episode. Everything else (embodiment,
sensors, cameras, perturbations, the 60 Hz loop, action checks) is the env's.

A task's class docstring is its page: Description / Randomization / Success / Failure /
Perturbations sections, the privileged layout's field names and the object table. ``tasks/probe``
is the smallest complete task and the template: copy its folder (task.py, expert.py, README.md)
to start a new one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import mujoco
import numpy as np

from vtbench.core.privileged import PrivilegedLayout
from vtbench.core.reward import SUCCESS_BONUS, Stages
from vtbench.sensors.specs import TactileSpec
from vtbench.sim.gripper import GripperNames


@dataclass
class Scene:
    """What the env shares with its task: the embodiment, gripper names and (after compile) sensors.

    ``contacts`` is the latest physics step's :class:`vtbench.sim.contacts.ContactForces`, which
    the env refreshes after every control step's physics: a task's material model reads its
    contact forces there (``after_step`` runs after it is refreshed) instead of walking MuJoCo's
    contact list itself. ``sensor`` holds the pads' state as of the previous control step while
    ``after_step`` runs (the sensor is updated after it) and this step's from ``after_sensing`` on.

    ``changed_textures``: ids of textures whose pixels (``model.tex_data``) the task rewrote, e.g.
    marks that fade as they are wiped off. The env uploads them to its renderers before the next
    frame and empties the set; one textured mesh costs a camera far less than many small geoms
    recoloured through ``geom_rgba``.
    """

    tactile_spec: TactileSpec
    gripper: GripperNames
    embodiment: Any  # vtbench.sim.embodiments.Embodiment
    control_dt: float
    sensor: Any = None  # vtbench.sensors.tactile.TactileSensor, set after compilation
    contacts: Any = None  # vtbench.sim.contacts.ContactForces, refreshed after each physics step
    changed_textures: set[int] = field(default_factory=set)


@dataclass(frozen=True)
class TcpStart:
    """Where the episode starts: TCP position (m, world), orientation (3x3) and gripper width [0, 1].

    ``width`` is the commanded width held while the scene settles; ``finger_width`` (default: the
    same) is where the fingers are placed. A task that starts with a tool held by friction places
    the fingers touching the tool (``finger_width``) and commands a squeeze (``width`` below it), so
    the grip force ramps up during the settle steps instead of starting from an interpenetration.
    """

    pos: np.ndarray
    mat: np.ndarray
    width: float
    finger_width: float | None = None


# Height variants (metres the object's support is raised): the training range, drawn per episode
# when a task's ``height_offset`` is None, and the two unseen heights of the G protocol.
TRAIN_HEIGHT_RANGE = (0.0, 0.02)
UNSEEN_HEIGHTS = (0.04, 0.06)


@dataclass
class Evaluation:
    """A task's judgement of the current state.

    ``fail`` is an empty string while nothing failed, else a short reason ("dropped", "crushed", ...).
    ``progress`` lies in [0, 1]. ``extra`` holds task-specific measurements for ``info``.
    """

    success: bool
    fail: str = ""
    progress: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)


GRIPPER_DOWN = np.diag([1.0, -1.0, -1.0])  # TCP frame with the approach axis (+z) pointing down


class Task:
    """Base class of a task family; subclasses set the class attributes and override the hooks."""

    name: ClassVar[str]  # family name, e.g. "wipe"; the env id is derived: VT-Wipe-v{version}
    version: ClassVar[int] = 0
    Config: ClassVar[type]  # frozen dataclass of the task's kwargs with defaults
    objects: ClassVar[dict[str, Any]] = {}
    train_objects: ClassVar[tuple[str, ...]] = ()
    eval_objects: ClassVar[tuple[str, ...]] = ()
    max_episode_steps: ClassVar[int] = 600
    # Named fields of ``obs["privileged"]``; the task's page lists every name.
    privileged_layout: ClassVar[PrivilegedLayout] = PrivilegedLayout()
    # The fields of ``privileged_layout`` a camera could measure: poses and geometry of the
    # object and tool, never physical parameters (mass, friction, strength), progress counters
    # or an expert's own bookkeeping. The state-oracle agents read these instead of the image,
    # which separates perceiving the object from imitating the expert.
    observable_fields: ClassVar[tuple[str, ...]] = ()
    perturbation_body: ClassVar[str | None] = None  # body the P-protocol displacement moves
    # How set-points move between control steps: "hold" or "linear" (a ramp over the substeps);
    # see vtbench.sim.arena.PhysicsConfig. A task's expert is tuned for its choice.
    setpoint_interpolation: ClassVar[str] = "hold"

    def __init__(self, config):
        self.config = config

    @classmethod
    def observable_columns(cls) -> tuple[int, ...]:
        """Where ``observable_fields`` lie in the privileged vector (flat indices, in order)."""
        return cls.privileged_layout.columns(cls.observable_fields)

    @classmethod
    def env_id(cls) -> str:
        return f"VT-{cls.name.capitalize()}-v{cls.version}"

    # -- scene -----------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec, scene: Scene) -> None:
        """Adds the task's props (bodies, geoms, meshes) to the arena spec."""

    def bind(self, model: mujoco.MjModel, scene: Scene) -> None:
        """Resolves names to ids once the model is compiled."""

    # -- episode ---------------------------------------------------------------------------------
    def initial_tcp(self, rng: np.random.Generator) -> TcpStart:
        raise NotImplementedError

    def initialize_episode(self, model, data, rng: np.random.Generator, scene: Scene) -> None:
        """Places props after the embodiment has been placed at ``initial_tcp``."""

    def after_step(self, model, data, scene: Scene) -> None:
        """Called once per control step after physics: material models update here.

        The step's contact forces are in ``scene.contacts``
        (:class:`vtbench.sim.contacts.ContactForces`), e.g. ``scene.contacts.between(tool, work)``.
        The tactile sensor has not been updated yet: ``scene.sensor`` is the previous step's.
        """

    def after_sensing(self, model, data, scene: Scene) -> None:
        """Called once per control step after the tactile update, and once at reset after the
        settle steps: per-step bookkeeping (hold and drop counters, peaks, latched failures).

        It is the one place a task's judgement state advances, so ``evaluate`` and ``reward`` can
        be pure reads, and what it reads of ``scene.sensor`` is this step's.
        """

    def evaluate(self, model, data, scene: Scene) -> Evaluation:
        """The judgement of the current state; reads state and never changes it (the env may
        call it more than once per step)."""
        raise NotImplementedError

    def interaction_contact(self, model, data, scene: Scene) -> bool:
        """Whether the task's interaction is in contact now (``info["contact"]``).

        Default: either pad touches something. Tasks whose tool is held from the start override it
        with tool-on-workpiece contact, since the pads always feel the held tool: this is what the
        effective contact ratio, the ``after_contact_steps`` trigger and the recovery time after a
        perturbation measure. ``info["pad_contact"]`` keeps the raw pad flag.
        """
        return scene.sensor.in_contact

    def stages(self, model, data, scene: Scene, evaluation: Evaluation) -> Stages:
        """Where the episode stands in the shared reward stages (:mod:`vtbench.core.reward`):
        the working point's distance to its target, the right kind of touch, the hold.

        The env turns them, with ``evaluation.progress``, into the potential-based ``reach``,
        ``touch``, ``grasp`` and ``progress`` terms. A pure read, like ``evaluate``."""
        raise NotImplementedError(f"task {self.name!r} defines no reward stages (Task.stages)")

    def reward(self, model, data, scene: Scene, evaluation: Evaluation) -> dict[str, float]:
        """The task's own reward terms; the env adds the staged terms and sums them all.
        Default: the success bonus.

        Positive terms here are bonuses for what ends an episode well (success); everything
        that should guide a learner along the way belongs in :meth:`stages`, whose potential
        differences cannot be farmed. Per-step penalties (overload, slip) are costs. Like
        ``evaluate`` a pure read: a term that needs the previous step's value keeps it in
        ``after_step`` or ``after_sensing``."""
        return {"success": SUCCESS_BONUS * float(evaluation.success)}

    def episode_stats(self) -> dict[str, float]:
        """The family's statistics of the episode so far (peak task forces, slip, material
        progress), kept up to date in ``after_step`` / ``after_sensing``.

        The evaluation runner reads them when an episode ends into the record's ``stats`` and
        averages each over a cell's episodes in the metric tables, beside the contact ratio, peak
        pad force and contact-area deciles it records for every task. Names say their unit.
        """
        return {}

    def privileged(self, model, data) -> np.ndarray:
        """The privileged vector, laid out as ``privileged_layout`` (build it with its ``pack``)."""
        return np.zeros(self.privileged_layout.size)

    def expert(self):
        """Returns the scripted expert agent of this family (``vtbench.agents`` protocol)."""
        raise NotImplementedError(f"task {self.name!r} has no scripted expert")
