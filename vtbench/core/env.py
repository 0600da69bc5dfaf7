"""VTEnv: the one step loop every vtbench task runs in.

One control step (60 Hz by default):

    validate action -> step-phase perturbations -> controller writes data.ctrl -> physics substeps
    (600 Hz; the native tactile sensor is computed on the last substep only) -> task material update
    -> tactile physics (every control step) and publication (at the sensor's rate) -> task
    bookkeeping (``after_sensing``) -> camera frames when due (15 Hz) -> task.evaluate (a pure
    read) -> observation, reward, flags, info.

Evaluation and data collection both go through this path, so what a policy sees in evaluation is
exactly what the demonstrations recorded.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from vtbench.core.errors import check_range, unknown_name
from vtbench.core.registry import get_task
from vtbench.core.reward import DEFORMATION_COST, FAILURE_PENALTY, REWARD_MODES, StageShaping
from vtbench.core.task import Evaluation, Scene
from vtbench.perturb import ActivePerturbation, Perturbation, PerturbContext, from_dict
from vtbench.sensors.specs import get_sensor
from vtbench.sensors.tactile import TactileSensor
from vtbench.sim.arena import PhysicsConfig, new_arena, physics_step
from vtbench.sim.camera import camera_mount
from vtbench.sim.contacts import ContactForces
from vtbench.sim.embodiments import make_embodiment
from vtbench.sim.wrench import WRENCH_BOUND_N, WRENCH_BOUND_NM, WristWrench

OBS_MODES = ("state", "tactile", "rgb_tactile", "all")
TACTILE_BOUND_MM = 10.0
DEPTH_FAR_M = 3.0


@dataclasses.dataclass(frozen=True)
class ActionScale:
    """Maps the normalised action in [-1, 1]^7 to commands.

    a[0:3] * max_translation_m: TCP translation per control step, world frame (0.6 m/s at 60 Hz);
    a[3:6] * max_rotation_rad: TCP rotation per control step, axis-angle in the world frame;
    a[6]: absolute gripper width target, -1 closed .. +1 fully open (width = (a[6] + 1) / 2).
    The commanded pose integrates these deltas; it may lead the measured TCP by at most
    ``max_lead_m``, which bounds the force a position-controlled arm can build up against contact.
    """

    max_translation_m: float = 0.01
    max_rotation_rad: float = 0.05
    max_lead_m: float = 0.03


WORKSPACE_LOW = np.array([-0.35, -0.45, -0.03])
WORKSPACE_HIGH = np.array([0.45, 0.45, 0.6])


class VTEnv(gym.Env):
    """Visuo-tactile manipulation env; the task family is a constructor argument.

    Create it through the registry: ``gym.make("VT-Wipe-v0", embodiment="tacumi", sensor="xense")``.
    Env kwargs: ``embodiment`` (xarm7 | tacumi), ``sensor`` (xense | gelsight_mini | tac3d),
    ``obs_mode`` (state | tactile | rgb_tactile | all), ``image_size`` (int or (h, w)),
    ``privileged`` (add the task's object/tool state), ``wrench`` (add the wrist force/torque
    sensor's 6-D reading, :mod:`vtbench.sim.wrench`; in ``all`` too), ``camera_hz``, ``render_mode``
    ("rgb_array"), ``reward_mode`` ("staged": the staged dense terms of :mod:`vtbench.core.reward`;
    "progress": only the task's progress term, the reward without staging). Every other kwarg goes to the task's ``Config`` dataclass. Episodes are limited
    by the TimeLimit wrapper ``gym.make`` adds (the task's ``max_episode_steps``).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 60}

    def __init__(
        self,
        task: str,
        embodiment: str = "xarm7",
        sensor: str = "xense",
        obs_mode: str = "rgb_tactile",
        image_size: int | tuple[int, int] = 96,
        privileged: bool = False,
        wrench: bool = False,
        max_episode_steps: int | None = None,
        camera_hz: float = 15.0,
        control_hz: float = 60.0,
        render_mode: str | None = None,
        reward_mode: str = "staged",
        **task_kwargs: Any,
    ):
        task_cls = get_task(task)
        if obs_mode not in OBS_MODES:
            raise unknown_name("obs_mode", obs_mode, OBS_MODES)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise unknown_name("render_mode", render_mode, self.metadata["render_modes"])
        if reward_mode not in REWARD_MODES:
            raise unknown_name("reward_mode", reward_mode, REWARD_MODES)
        check_range("control_hz", control_hz, 10.0, 1000.0)
        check_range("camera_hz", camera_hz, 1.0, control_hz)
        if isinstance(image_size, int):
            image_size = (image_size, image_size)
        for s in image_size:
            check_range("image_size", s, 16, 640)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.task = task_cls(_make_config(task_cls, task_kwargs))
        self.obs_mode = obs_mode
        self.privileged_obs = privileged or obs_mode == "all"
        self.wrench_obs = bool(wrench) or obs_mode == "all"
        self.render_mode = render_mode
        self.tactile_spec = get_sensor(sensor)
        self.physics = PhysicsConfig(
            control_hz=control_hz, setpoint_interpolation=task_cls.setpoint_interpolation
        )
        self.control_dt = 1.0 / control_hz
        self.camera_every = max(1, round(control_hz / camera_hz))
        # gym.make wraps the env in a TimeLimit of the task's max_episode_steps (override it with
        # gym.make(..., max_episode_steps=N)); this kwarg is the limit for a directly built VTEnv.
        self.max_episode_steps = max_episode_steps
        if max_episode_steps is not None:
            check_range("max_episode_steps", max_episode_steps, 1, 10**7)
        self.action_scale = ActionScale()
        self.metadata = {**self.metadata, "render_fps": control_hz}

        arena = new_arena(self.physics)
        self.embodiment = make_embodiment(embodiment)
        names = self.embodiment.build(arena, self.tactile_spec)
        self.scene = Scene(self.tactile_spec, names, self.embodiment, self.control_dt)
        self.task.build(arena, self.scene)
        self.model = arena.compile()
        self.data = mujoco.MjData(self.model)
        self._ctrl_prev = self.data.ctrl.copy()
        self.embodiment.bind(self.model)
        self.sensor = TactileSensor(self.model, self.tactile_spec, names)
        self.wrist_wrench = WristWrench(self.model, names.hand_body)
        self.scene.sensor = self.sensor
        self.scene.contacts = ContactForces(self.model, self.data)
        self.task.bind(self.model, self.scene)
        self._pristine = {
            k: getattr(self.model, k).copy()
            for k in (
                "body_pos",
                "body_quat",
                "body_mass",
                "body_inertia",
                "geom_friction",
                "geom_rgba",
                "geom_size",
                "geom_pos",
                "geom_quat",
                "cam_pos",
                "cam_quat",
            )
        }
        self._cameras = {"rgb_wrist": names.wrist_camera, "rgb_third": "third_cam"}
        self.wrist_camera = self._wrist_camera_calibration(names.wrist_camera)
        self._renderer = None
        self._depth_renderer = None
        self.observation_space = self._build_observation_space()
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.spec_kwargs = {
            "task": task,
            "embodiment": embodiment,
            "sensor": self.tactile_spec.name,
            "obs_mode": obs_mode,
            "image_size": list(self.image_size),
            "privileged": privileged,
            "wrench": bool(wrench),
            "max_episode_steps": max_episode_steps,
            "camera_hz": camera_hz,
            "control_hz": control_hz,
            "reward_mode": reward_mode,
            **dataclasses.asdict(self.task.config),
        }
        self._closed = False
        self._episode_ready = False
        self._shaping = StageShaping(REWARD_MODES[reward_mode])

    def _wrist_camera_calibration(self, camera: str) -> dict[str, Any]:
        """The wrist camera's intrinsics and its fixed mount in the TCP frame (what a calibrated
        robot knows; the point-cloud helper needs both), read from a scratch state: the camera
        rides on the hand, so the mount does not depend on the configuration."""
        scratch = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, scratch)
        mujoco.mj_camlight(self.model, scratch)
        pos, mat = self.embodiment.tcp_pose(scratch)
        mount = camera_mount(self.model, scratch, camera, pos, mat)
        return {
            "camera": camera,
            "fovy_deg": float(self.model.cam_fovy[self.model.camera(camera).id]),
            "mount_pos": mount.pos.tolist(),
            "mount_rot": mount.rot.tolist(),
        }

    # ---------------------------------------------------------------------------------------------
    def _build_observation_space(self) -> spaces.Dict:
        h, w = self.image_size
        s = self.tactile_spec
        tactile = spaces.Box(-TACTILE_BOUND_MM, TACTILE_BOUND_MM, (s.rows, s.cols, 3), np.float32)
        proprio_low = np.array([-2, -2, -2, -1, -1, -1, -1, -1, -1, 0], np.float32)
        proprio_high = np.array([2, 2, 2, 1, 1, 1, 1, 1, 1, 1.05], np.float32)
        horizon = 1.0e4  # seconds: a finite bound on the timestamps far beyond any episode
        obs = {
            "proprio": spaces.Box(proprio_low, proprio_high, dtype=np.float32),
            "timestamps": spaces.Box(0.0, horizon, (3,), np.float32),
        }
        if self.obs_mode != "state":
            obs["tactile_left"] = tactile
            obs["tactile_right"] = tactile
        if self.obs_mode in ("rgb_tactile", "all"):
            obs["rgb_wrist"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
        if self.obs_mode == "all":
            obs["rgb_third"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
            obs["depth_wrist"] = spaces.Box(0.0, DEPTH_FAR_M, (h, w), np.float32)
        if self.wrench_obs:
            bound = np.repeat([WRENCH_BOUND_N, WRENCH_BOUND_NM], 3).astype(np.float32)
            obs["wrench"] = spaces.Box(-bound, bound, dtype=np.float32)
        size = self.task.privileged_layout.size
        if self.privileged_obs and size:
            obs["privileged"] = spaces.Box(-10.0, 10.0, (size,), np.float32)
        return spaces.Dict(obs)

    # ---------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"perturbations"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: ['perturbations']")
        m, d = self.model, self.data
        for k, v in self._pristine.items():
            getattr(m, k)[:] = v
        mujoco.mj_resetData(m, d)
        # Note: mj_setConst recomputes geom_sameframe; a task that re-orients a geom at run time
        # must clear that flag for the geom, or MuJoCo ignores the new geom_quat.
        mujoco.mj_setConst(m, d)
        rng = self.np_random
        self._perturb_rng = np.random.default_rng(int(rng.integers(2**63)))
        sensor_seed = int(rng.integers(2**63))
        self._sensor_rng = np.random.default_rng(sensor_seed)
        # Its own stream: the wrench's noise leaves every other draw of the episode as it was.
        self._wrench_rng = np.random.default_rng([sensor_seed, 0x57])
        start = self.task.initial_tcp(rng)
        self.embodiment.place(m, d, start.pos, start.mat, start.width, start.finger_width)
        mujoco.mj_forward(m, d)
        self.task.initialize_episode(m, d, rng, self.scene)
        self._ctrl_prev = d.ctrl.copy()  # the set-points a "linear" first step ramps from
        self.sensor.reset(self._sensor_rng)
        self._target_pos = np.array(start.pos, dtype=float)
        self._target_mat = np.array(start.mat, dtype=float)
        self._target_width = float(start.width)
        self._step = 0
        self._contact_steps = 0
        self._max_deformation = 0.0
        self._perturbations: list[ActivePerturbation] = []
        self._applied: list[dict[str, Any]] = []
        for p in options.get("perturbations", []) or []:
            self._perturbations.append(ActivePerturbation(from_dict(p)))
        # Settle: hold the start pose for a few control steps so contacts (a held tool) form.
        for _ in range(6):
            self._physics_step()
        self._rgb_stamp = 0.0
        self._frames: dict[str, np.ndarray] = {}
        self._episode_ready = True
        self._sense_tactile(force_publish=True)
        self.task.after_sensing(m, d, self.scene)
        evaluation = self.task.evaluate(m, d, self.scene)
        self._shaping.reset(self.task.stages(m, d, self.scene, evaluation), evaluation.progress)
        self._contact = bool(self.task.interaction_contact(m, d, self.scene))
        self._sense_cameras(force_publish=True)
        obs = self._observation()
        self._last_obs = obs
        return obs, self._info(evaluation, {}, clipped=False, fail="")

    def step(self, action):
        if not self._episode_ready:
            raise RuntimeError("call reset() before step()")
        a, clipped = self._check_action(action)
        m, d = self.model, self.data
        self._run_perturbations()
        self._apply_action(a)
        unstable = not self._physics_step()
        self._step += 1
        if unstable:
            return self._unstable()
        self.task.after_step(m, d, self.scene)
        self._sense_tactile(force_publish=False)
        self.task.after_sensing(m, d, self.scene)
        evaluation = self.task.evaluate(m, d, self.scene)
        self._contact = bool(self.task.interaction_contact(m, d, self.scene))
        if self._contact:
            self._contact_steps += 1
        self._sense_cameras(force_publish=False)  # after evaluate: damage visuals show this step
        fail = evaluation.fail
        if not fail and self.sensor.deformation > self.tactile_spec.damage_limit:
            fail = "sensor_damage"
        success = evaluation.success and not fail
        terms = self._shaping.step(
            self.task.stages(m, d, self.scene, evaluation), evaluation.progress
        )
        own = self.task.reward(m, d, self.scene, evaluation)
        clash = sorted(set(own) & set(terms))
        if clash:
            raise ValueError(
                f"task {self.task.name!r} reward terms {clash} clash with the staged terms"
            )
        terms.update(own)
        terms["deformation_penalty"] = -DEFORMATION_COST * self.sensor.deformation
        if fail:
            terms["failure"] = -FAILURE_PENALTY
        reward = float(sum(terms.values()))
        terminated = bool(success or fail)
        limit = self.max_episode_steps
        truncated = bool(not terminated and limit is not None and self._step >= limit)
        obs = self._observation()
        self._last_obs = obs
        info = self._info(evaluation, terms, clipped=clipped, fail=fail)
        if terminated or truncated:
            self._episode_ready = False
        return obs, reward, terminated, truncated, info

    # ---------------------------------------------------------------------------------------------
    def _check_action(self, action) -> tuple[np.ndarray, bool]:
        a = np.asarray(action)
        if a.shape != (7,):
            raise ValueError(f"action must have shape (7,), got shape {a.shape}")
        if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            raise ValueError(f"action must be a real number array, got dtype {a.dtype}")
        a = a.astype(np.float64)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(
                f"action has non-finite components at indices {bad.tolist()}: {a[bad].tolist()}"
            )
        clipped = bool(np.any(np.abs(a) > 1.0))
        return np.clip(a, -1.0, 1.0), clipped

    def _apply_action(self, a: np.ndarray) -> None:
        s = self.action_scale
        pos, _ = self.embodiment.tcp_pose(self.data)
        target = self._target_pos + a[:3] * s.max_translation_m
        lead = target - pos
        dist = np.linalg.norm(lead)
        if dist > s.max_lead_m:
            target = pos + lead * (s.max_lead_m / dist)
        self._target_pos = np.clip(target, WORKSPACE_LOW, WORKSPACE_HIGH)
        rotvec = a[3:6] * s.max_rotation_rad
        angle = float(np.linalg.norm(rotvec))
        if angle > 1e-12:
            quat = np.zeros(4)
            mujoco.mju_axisAngle2Quat(quat, rotvec / angle, angle)
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, quat)
            self._target_mat = rot.reshape(3, 3) @ self._target_mat
        self._target_width = float((a[6] + 1.0) / 2.0)
        self.command(self._target_pos, self._target_mat, self._target_width)

    def hold_action(self) -> np.ndarray:
        """The action that keeps the commanded pose and gripper width (zero motion)."""
        a = np.zeros(7, np.float32)
        a[6] = 2.0 * self._target_width - 1.0
        return a

    def command(self, tcp_pos, tcp_mat, width) -> None:
        """Writes actuation for an absolute TCP pose target (used by actions and by experts)."""
        self.embodiment.command(self.model, self.data, tcp_pos, tcp_mat, width)

    def _physics_step(self) -> bool:
        ramp_from = self._ctrl_prev if self.physics.setpoint_interpolation == "linear" else None
        stable = physics_step(self.model, self.data, self.physics.substeps, ramp_from)
        self._ctrl_prev[:] = self.data.ctrl
        self.scene.contacts = ContactForces(self.model, self.data)
        return stable

    def _sense_tactile(self, force_publish: bool) -> None:
        now = self._step * self.control_dt
        self.sensor.step(
            self.model,
            self.data,
            now,
            self.control_dt,
            self._sensor_rng,
            publish=force_publish,
            contacts=self.scene.contacts,
        )
        self._max_deformation = max(self._max_deformation, self.sensor.deformation)

    def _sense_cameras(self, force_publish: bool) -> None:
        now = self._step * self.control_dt
        due = force_publish or self._step % self.camera_every == 0
        if self.obs_mode in ("rgb_tactile", "all") and due:
            self._render_frames()
            self._rgb_stamp = now

    def _run_perturbations(self) -> None:
        ctx = None
        for p in self._perturbations:
            if p.done:
                continue
            if p.started_step is None:
                if not p.spec.triggered(self._step, self._contact_steps):
                    continue
                ctx = ctx or self._perturb_context()
                p.started_step = self._step
                p.steps_left = max(1, round(p.spec.duration_s / self.control_dt))
                p.state = p.spec.begin(ctx, self._perturb_rng)
                self._applied.append({**p.spec.to_dict(), "step": self._step, **_jsonable(p.state)})
            ctx = ctx or self._perturb_context()
            total = max(1, round(p.spec.duration_s / self.control_dt))
            p.spec.apply(ctx, p.state, 1.0 / total)
            p.steps_left -= 1
            if p.steps_left <= 0:
                p.spec.end(ctx, p.state)
                p.done = True

    def _perturb_context(self) -> PerturbContext:
        return PerturbContext(self.model, self.data, self.task.perturbation_body, self.sensor)

    def perturb(self, perturbation: Perturbation | dict) -> None:
        """Applies a perturbation now (its trigger is ignored); it runs over its duration."""
        if not self._episode_ready:
            raise RuntimeError("call reset() before perturb()")
        spec = from_dict(perturbation)
        spec = dataclasses.replace(spec, at_step=self._step, after_contact_steps=None)
        self._perturbations.append(ActivePerturbation(spec))
        self._run_perturbations()

    def _unstable(self):
        self._episode_ready = False
        terms = {"failure": -FAILURE_PENALTY}
        info = self._info(
            Evaluation(False, "sim_unstable"), terms, clipped=False, fail="sim_unstable"
        )
        return self._last_obs, -FAILURE_PENALTY, False, True, info

    # ---------------------------------------------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        pos, mat = self.embodiment.tcp_pose(self.data)
        now = self._step * self.control_dt
        # Orientation as the first two columns of the rotation matrix: continuous, unlike quaternions.
        proprio = np.concatenate([pos, mat[:, 0], mat[:, 1], [self.embodiment.width(self.data)]])
        obs = {
            "proprio": np.clip(
                proprio,
                self.observation_space["proprio"].low,
                self.observation_space["proprio"].high,
            ).astype(np.float32),
            "timestamps": np.array([now, self.sensor.stamp, self._rgb_stamp], np.float32),
        }
        if self.obs_mode != "state":
            obs["tactile_left"] = np.clip(
                self.sensor.fields[0], -TACTILE_BOUND_MM, TACTILE_BOUND_MM
            )
            obs["tactile_right"] = np.clip(
                self.sensor.fields[1], -TACTILE_BOUND_MM, TACTILE_BOUND_MM
            )
        for key in ("rgb_wrist", "rgb_third", "depth_wrist"):
            if key in self.observation_space.spaces:
                obs[key] = self._frames[key].copy()
        if self.wrench_obs:
            w = self.wrist_wrench.read(self.scene.contacts, pos, mat, self._wrench_rng)
            space = self.observation_space["wrench"]
            obs["wrench"] = np.clip(w, space.low, space.high).astype(np.float32)
        if "privileged" in self.observation_space.spaces:
            obs["privileged"] = np.clip(
                self.task.privileged(self.model, self.data), -10, 10
            ).astype(np.float32)
        return obs

    def _info(self, evaluation: Evaluation, terms: dict, clipped: bool, fail: str) -> dict:
        success = bool(evaluation.success and not fail)
        fl, fr = self.sensor.normal_forces
        return {
            "is_success": success,
            "success": success,
            "fail": fail,
            "progress": float(evaluation.progress),
            "contact": self._contact,
            "pad_contact": bool(self.sensor.in_contact),
            "deformation": float(self.sensor.deformation),
            "tangential_deformation": float(self.sensor.tangential_deformation),
            "max_deformation": float(self._max_deformation),
            "contact_area": float(self.sensor.contact_area),
            "normal_force": (float(fl), float(fr)),
            "perturbations": [dict(p) for p in self._applied],
            "reward_terms": {k: float(v) for k, v in terms.items()},
            "action_clipped": clipped,
            "step": self._step,
            **{k: float(v) for k, v in evaluation.extra.items()},
        }

    # ---------------------------------------------------------------------------------------------
    def _ensure_renderers(self):
        if self._renderer is None:
            h, w = self.image_size
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
        if self.obs_mode == "all" and self._depth_renderer is None:
            h, w = self.image_size
            self._depth_renderer = mujoco.Renderer(self.model, height=h, width=w)
            self._depth_renderer.enable_depth_rendering()

    def _upload_changed_textures(self) -> None:
        """Sends the textures the task rewrote to every renderer's GL context (a renderer made
        later reads ``model.tex_data`` when it is created)."""
        changed = self.scene.changed_textures
        if not changed:
            return
        for r in (self._renderer, self._depth_renderer):
            if r is None:
                continue
            # mujoco.Renderer keeps its GL and mjr contexts private and has no upload method.
            if r._gl_context is not None:
                r._gl_context.make_current()
            for tex in changed:
                mujoco.mjr_uploadTexture(self.model, r._mjr_context, tex)
        changed.clear()

    def _render_frames(self) -> None:
        self._ensure_renderers()
        self._upload_changed_textures()
        for key, cam in self._cameras.items():
            if key in self.observation_space.spaces:
                self._renderer.update_scene(self.data, camera=cam)
                self._frames[key] = self._renderer.render()
        if "depth_wrist" in self.observation_space.spaces:
            self._depth_renderer.update_scene(self.data, camera=self._cameras["rgb_wrist"])
            depth = self._depth_renderer.render()
            self._frames["depth_wrist"] = np.clip(depth, 0, DEPTH_FAR_M).astype(np.float32)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        self._ensure_renderers()
        self._upload_changed_textures()
        self._renderer.update_scene(self.data, camera="third_cam")
        return self._renderer.render()

    def close(self):
        for r in (self._renderer, self._depth_renderer):
            if r is not None:
                r.close()
        self._renderer = self._depth_renderer = None
        self._closed = True


def _make_config(task_cls, kwargs: dict):
    fields = {f.name for f in dataclasses.fields(task_cls.Config)}
    unknown = set(kwargs) - fields
    if unknown:
        env_kwargs = [
            "embodiment",
            "sensor",
            "obs_mode",
            "image_size",
            "privileged",
            "wrench",
            "max_episode_steps",
            "camera_hz",
            "control_hz",
            "render_mode",
        ]
        raise TypeError(
            f"unknown kwarg(s) {sorted(unknown)} for {task_cls.env_id()}; env kwargs: {env_kwargs}; "
            f"task kwargs: {sorted(fields)}"
        )
    return task_cls.Config(**kwargs)


def _jsonable(state: dict) -> dict:
    out = {}
    for k, v in state.items():
        out[k] = v.item() if isinstance(v, np.generic) else v
    return out
