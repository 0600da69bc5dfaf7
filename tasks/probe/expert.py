"""The scripted expert of VT-Probe-v0: close on the indenter by touch, then lift and hold it."""

from __future__ import annotations

import numpy as np

from vtbench.agents.scripted import ScriptedExpert, normal_load

from .task import LIFT_HEIGHT_M, PRIVILEGED


class ProbeExpert(ScriptedExpert):
    """Approach, close until both pads feel the indenter, squeeze a little more, lift (speeding up
    over a quarter second), hold."""

    contact_load_mm = 0.4  # summed normal marker displacement meaning "touching"
    squeeze_width = 0.1  # extra closing (normalised width) past first contact: ~2.5 N per pad
    lift_max_speed = 0.0015  # m per control step (90 mm/s)
    lift_accel = 0.0001  # m per control step^2: full speed after 15 steps (0.25 s)

    def reset(self, spec, seed):
        super().reset(spec, seed)
        self.width = 1.0
        self.contact_width = None

    def act(self, obs):
        pos = obs["proprio"][:3]
        p = PRIVILEGED.read(obs["privileged"])
        obj = p["indenter_pos"]
        half = float(p["half_height"])
        loads = normal_load(obs["tactile_left"]), normal_load(obs["tactile_right"])
        grasp_z = obj[2] + 0.3 * half
        if self.phase == "start":
            self.set_phase("approach")
        if self.phase == "approach":
            target = np.array([obj[0], obj[1], grasp_z + 0.06])
            if np.linalg.norm(target - pos) < 0.004:
                self.set_phase("descend")
            return self.action(self.toward(pos, target, 0.006), self.width)
        if self.phase == "descend":
            target = np.array([obj[0], obj[1], grasp_z])
            if np.linalg.norm(target - pos) < 0.003:
                self.set_phase("close")
            return self.action(self.toward(pos, target, 0.004), self.width)
        if self.phase == "close":
            if min(loads) > self.contact_load_mm and self.contact_width is None:
                self.contact_width = self.width
            if self.contact_width is not None:
                self.width = max(self.contact_width - self.squeeze_width, self.width - 0.004)
                if self.width <= self.contact_width - self.squeeze_width + 1e-9:
                    self.set_phase("lift")
                    self.lift_from = float(pos[2])
                    self.lift_speed = 0.0
            else:
                self.width = max(0.0, self.width - 0.01)
            return self.action(np.zeros(3), self.width, noise=False)
        rising = pos[2] < self.lift_from + 2 * LIFT_HEIGHT_M
        # Accelerate into the lift: a sudden 90 mm/s jerks the indenter's inertia into the pads'
        # grip within one step, a shear spike over the gel's damage limit.
        self.lift_speed = min(self.lift_max_speed, self.lift_speed + self.lift_accel)
        return self.action(np.array([0.0, 0.0, self.lift_speed if rising else 0.0]), self.width)
