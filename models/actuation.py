"""Applies every module's PWM duties to a compiled model, whatever the fidelity.

``vibration``: the duty drives the rotor actuators. ``contact`` and ``planar``:
the duty sets the averaged drive (twist and drag of the drive actuators) and
the Coulomb friction of a module whose motors are off or on (models/drive.py).
Noise (models/noise.py) scales the duty the same way at every level.
"""

from __future__ import annotations

import mujoco
import numpy as np

from kilotwin.models import checks, names
from kilotwin.models.drive import DriveParams, drag_vector, drive_twists, duty_fraction
from kilotwin.models.fidelity import Fidelity
from kilotwin.models.kilobot import LEG_TIP_NAMES, KilobotParams
from kilotwin.models.noise import NoiseParams, draw_cycle_noise, draw_motor_gains

GRAVITY_M_S2 = 9.81


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, labels: list[str]) -> np.ndarray:
    out = [mujoco.mj_name2id(model, obj, label) for label in labels]
    missing = [label for label, i in zip(labels, out, strict=True) if i < 0]
    if missing:
        raise KeyError(f"model has no {obj.name} named {missing[:3]}")
    return np.array(out, dtype=int)


class MotorDrive:
    """The motors of n modules: noise draws, and what a duty does to the model."""

    def __init__(
        self,
        model: mujoco.MjModel,
        n_modules: int,
        fidelity: Fidelity,
        kilobot: KilobotParams,
        drive: DriveParams,
        noise: NoiseParams,
        rng: np.random.Generator,
    ):
        checks.raise_if(noise.problems() + drive.problems(), "motor drive")
        self.model = model
        self.n_modules = n_modules
        self.fidelity = fidelity
        self.kilobot = kilobot
        self.drive = drive
        self.noise = noise
        self.rng = rng
        self.motor_gains = draw_motor_gains(n_modules, noise, rng)
        self.cycle_noise = np.ones((n_modules, 2))
        self._next_cycle_s = 0.0
        self._last_effective: np.ndarray | None = None
        ids = range(1, n_modules + 1)
        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        if fidelity.rotors:
            labels = [names.motor_actuator(i, s) for i in ids for s in ("left", "right")]
            self._motor_ids = _ids(model, act, labels).reshape(n_modules, 2)
        else:
            labels = [names.drive_actuator(i, a) for i in ids for a in names.DRIVE_AXES]
            self._drive_ids = _ids(model, act, labels).reshape(n_modules, 3)
            self._drag = drag_vector(drive)
            weight_n = kilobot.total_mass_kg * GRAVITY_M_S2
            if fidelity.joints == "planar":
                joints = [names.module_prefix(i) + j for i in ids for j in ("x", "y", "yaw")]
                jnt = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, joints)
                self._dofs = model.jnt_dofadr[jnt].reshape(n_modules, 3)
                radius = np.mean([np.hypot(*p) for p in kilobot.leg_positions_m().values()])
                self._friction_scale = np.array([weight_n, weight_n, weight_n * radius])
            else:
                legs = [names.module_part(i, leg) for i in ids for leg in LEG_TIP_NAMES]
                self._legs = _ids(model, mujoco.mjtObj.mjOBJ_GEOM, legs).reshape(n_modules, 3)

    def effective_duties(self, duties: np.ndarray, t_s: float) -> np.ndarray:
        """Duties after calibration error, battery and this period's actuation noise."""
        if self.noise.actuation_noise_std > 0 and t_s >= self._next_cycle_s:
            self.cycle_noise = draw_cycle_noise(self.n_modules, self.noise, self.rng)
            period = self.noise.actuation_noise_period_s
            self._next_cycle_s = (np.floor(t_s / period) + 1.0) * period
        return np.asarray(duties, dtype=float) * self.motor_gains * self.cycle_noise

    def apply(self, data: mujoco.MjData, duties: np.ndarray, t_s: float) -> None:
        """Set the model and data so that the next steps run with these (n, 2) duties."""
        effective = self.effective_duties(duties, t_s)
        if self._last_effective is not None and np.array_equal(effective, self._last_effective):
            return
        self._last_effective = effective
        if self.fidelity.rotors:
            data.ctrl[self._motor_ids] = np.clip(effective, 0.0, 255.0)
            return
        s = duty_fraction(effective, self.drive)
        twist = drive_twists(s[:, 0], s[:, 1], self.kilobot, self.drive)
        vibrating = (s.sum(axis=1) > 0)[:, None]
        drag = np.where(vibrating, self._drag[None, :], 0.0)
        data.ctrl[self._drive_ids] = twist
        self.model.actuator_gainprm[self._drive_ids, 0] = drag
        self.model.actuator_biasprm[self._drive_ids, 2] = -drag
        mu = np.where(vibrating[:, 0], self.drive.vibrating_friction, self.kilobot.floor_friction)
        if self.fidelity.joints == "planar":
            self.model.dof_frictionloss[self._dofs] = mu[:, None] * self._friction_scale
        else:
            self.model.geom_friction[self._legs, 0] = mu[:, None]

    def reset_cache(self) -> None:
        """Forget the last applied duties (after restoring a state)."""
        self._last_effective = None

    def get_state(self) -> dict:
        """The random state of the noise, for bit-identical save and restore."""
        return {
            "rng": self.rng.bit_generator.state,
            "cycle_noise": self.cycle_noise.copy(),
            "next_cycle_s": self._next_cycle_s,
        }

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.cycle_noise = state["cycle_noise"].copy()
        self._next_cycle_s = state["next_cycle_s"]
        self.reset_cache()
