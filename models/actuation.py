"""Applies every module's PWM duties to a compiled model, whatever the fidelity.

``vibration``: the duty drives the rotor actuators. ``contact`` and ``planar``:
the duty sets the averaged drive (twist and drag of the drive actuators) and
the Coulomb friction of a module whose motors are off or on (models/drive.py).
Noise (models/noise.py) scales the duty the same way at every level.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from kilotwin.models import checks, names
from kilotwin.models import portable_math as pm
from kilotwin.models.drive import (
    DriveParams,
    drag_vector,
    drive_twists,
    duty_fraction,
    pivot_twists,
)
from kilotwin.models.drive_aim import DriveAim
from kilotwin.models.fidelity import Fidelity
from kilotwin.models.kilobot import LEG_TIP_NAMES, KilobotParams
from kilotwin.models.noise import NoiseParams, draw_cycle_noise, draw_motor_gains

GRAVITY_M_S2 = 9.81
# kilolib spinup_motors(): both motors at full duty for 15 ms, then the duties asked for
# (the motor's own constant: the firmware's API and the calibration both use it).
SPINUP_S = 0.015
SPINUP_DUTY = 255
_NO_DRAG = np.zeros(3)
_TIME_TOLERANCE_S = 1e-9  # two times closer than this are the same instant
_VECTOR_WRITE_MODULES = 8  # more modules changed at once than this: written as arrays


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
        self._gain_rows = self.motor_gains.tolist()  # list forms for apply_modules
        self._noise_rows = self.cycle_noise.tolist()
        self._next_cycle_s = 0.0
        self._last_rows: list[list[float]] | None = None  # effective duties last written
        # counts the writes of _last_rows and _vibrating here, so that a compiled copy of
        # them (twin/compiled_window.py) knows when to take them again
        self.writes = 0
        self._aim: DriveAim | None = None  # the planar drive's tendons, aimed before each step
        self._aim_writer = None  # a compiled DriveAim.write (the twin's), or None: NumPy's
        ids = range(1, n_modules + 1)
        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        if fidelity.rotors:
            labels = [names.motor_actuator(i, s) for i in ids for s in ("left", "right")]
            self._motor_ids = _ids(model, act, labels).reshape(n_modules, 2)
        else:
            labels = [names.drive_actuator(i, a) for i in ids for a in names.DRIVE_AXES]
            self._drive_ids = _ids(model, act, labels).reshape(n_modules, 3)
            self._drive_id_lists = self._drive_ids.tolist()
            self._drag = drag_vector(drive)
            p_left, p_right = pivot_twists(kilobot, drive)
            forward = np.array([drive.forward_speed_m_s, 0.0, drive.forward_yaw_rate_rad_s])
            # drive_twists' terms as Python floats: one module is set per call (see _set_module)
            self._p_left, self._p_right = p_left.tolist(), p_right.tolist()
            self._p_mixed = (p_left + p_right - forward).tolist()
            self._vibrating: list[bool | None] = [None] * n_modules  # None: not yet written
            # views of the model arrays a drive write changes, and their values as Python floats
            # (a module's on/off switch writes 12 scalars: fancy indexing costs more than that)
            self._gain_view = model.actuator_gainprm[:, 0]
            self._bias_view = model.actuator_biasprm[:, 2]
            self._drag_list, self._no_drag_list = self._drag.tolist(), _NO_DRAG.tolist()
            weight_n = kilobot.total_mass_kg * GRAVITY_M_S2
            if fidelity.joints == "planar":
                self._aim = DriveAim.from_model(model, n_modules)
                joints = [names.module_prefix(i) + j for i in ids for j in ("x", "y", "yaw")]
                jnt = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, joints)
                self._dofs = model.jnt_dofadr[jnt].reshape(n_modules, 3)
                radius = np.mean([pm.hypot(*p) for p in kilobot.leg_positions_m().values()])
                self._friction_scale = np.array([weight_n, weight_n, weight_n * radius])
                self._friction_view = model.dof_frictionloss
                self._friction_ids = self._dofs.tolist()
                self._friction_factors = self._friction_scale.tolist()
            else:
                legs = [names.module_part(i, leg) for i in ids for leg in LEG_TIP_NAMES]
                self._legs = _ids(model, mujoco.mjtObj.mjOBJ_GEOM, legs).reshape(n_modules, 3)
                self._friction_view = model.geom_friction[:, 0]
                self._friction_ids = self._legs.tolist()
                self._friction_factors = [1.0, 1.0, 1.0]  # mu itself, sliding friction

    def step(self, data: mujoco.MjData, nstep: int) -> None:
        """``nstep`` physics steps with these motors (at the planar level the drive is
        aimed along each module's heading before every step: models/drive_aim.py)."""
        if self._aim is None:
            mujoco.mj_step(self.model, data, nstep)
        else:
            self._aim.step(self.model, data, nstep, self._aim_writer)

    def aim_now(self, data: mujoco.MjData) -> None:
        """Point the planar drive along the current pose (what :meth:`step` does before
        each step), so that quantities computed now (``mj_forward``) are current too."""
        if self._aim is not None:
            (self._aim_writer or self._aim.write)(self.model, data.qpos)

    def __getstate__(self) -> dict:
        """A copy or a pickle aims with NumPy (the same bits): a compiled writer holds
        pointers into this model and data only."""
        return {**self.__dict__, "_aim_writer": None}

    @property
    def aim(self) -> DriveAim | None:
        """The planar drive's aim tendons (None at the other levels)."""
        return self._aim

    def use_aim_writer(self, writer) -> None:
        """Aim with ``writer`` (the same bits as DriveAim.write, faster) from now on."""
        self._aim_writer = writer

    @property
    def next_noise_draw_s(self) -> float:
        """When effective_duties draws the next actuation noise (inf without that noise)."""
        return self._next_cycle_s if self.noise.actuation_noise_std > 0 else math.inf

    def noise_due(self, t_s: float) -> bool:
        """Whether a duty applied at ``t_s`` starts a new noise period (and draws its noise).

        Physics time is a sum of steps (2.4999999999999907 for 2.5 s), so the period
        boundary is compared within a nanosecond.
        """
        return t_s >= self.next_noise_draw_s - _TIME_TOLERANCE_S

    def effective_duties(self, duties: np.ndarray, t_s: float) -> np.ndarray:
        """Duties after calibration error, battery and this period's actuation noise."""
        if self.noise_due(t_s):
            self.cycle_noise = draw_cycle_noise(self.n_modules, self.noise, self.rng)
            self._noise_rows = self.cycle_noise.tolist()
            period = self.noise.actuation_noise_period_s
            self._next_cycle_s = (math.floor((t_s + _TIME_TOLERANCE_S) / period) + 1.0) * period
        return np.asarray(duties, dtype=float) * self.motor_gains * self.cycle_noise

    def apply(self, data: mujoco.MjData, duties: np.ndarray, t_s: float) -> None:
        """Set the model and data so that the next steps run with these (n, 2) duties.

        Only modules whose effective duty changed are written (usually one or two).
        """
        effective = self.effective_duties(duties, t_s)
        self.writes += 1
        rows = effective.tolist()
        last = self._last_rows
        ctrl = data.ctrl
        changed = [m for m, row in enumerate(rows) if last is None or row != last[m]]
        if len(changed) > _VECTOR_WRITE_MODULES and not self.fidelity.rotors:
            self._set_modules(ctrl, changed, effective[changed])
        else:
            for m in changed:
                self._write_module(ctrl, m, rows[m])
        self._last_rows = rows

    def apply_modules(
        self, data: mujoco.MjData, updates: list[tuple[int, int, int]], t_s: float
    ) -> bool:
        """:meth:`apply` for the modules in ``updates`` ((index, left, right)), others as they are.

        False (nothing done) when a full :meth:`apply` is needed: nothing applied
        yet, or a new noise period is due.
        """
        last = self._last_rows
        if last is None or self.noise_due(t_s):
            return False
        gains, noise, ctrl = self._gain_rows, self._noise_rows, data.ctrl
        self.writes += 1
        for m, left, right in updates:
            g, c = gains[m], noise[m]
            row = [float(left) * g[0] * c[0], float(right) * g[1] * c[1]]  # effective_duties
            if row != last[m]:
                last[m] = row
                self._write_module(ctrl, m, row)
        return True

    def _write_module(self, ctrl: np.ndarray, m: int, row: list[float]) -> None:
        """Module m's effective (left, right) duty into the model: rotors or averaged drive."""
        if self.fidelity.rotors:
            ctrl[self._motor_ids[m]] = [min(max(x, 0.0), 255.0) for x in row]  # np.clip
        else:
            self._set_module(ctrl, m, row[0], row[1])

    def _set_modules(self, ctrl: np.ndarray, modules: list[int], effective: np.ndarray) -> None:
        """:meth:`_set_module` for many modules at once (a noise draw changes them all).

        ``effective`` (k, 2): their effective duties, through the drive's own array
        functions (``duty_fraction``, ``drive_twists``), which ``_set_module`` spells out
        per module: the same operations in the same order, equal to the bit.
        """
        s = duty_fraction(effective, self.drive)
        ctrl[self._drive_ids[modules]] = drive_twists(s[:, 0], s[:, 1], self.kilobot, self.drive)
        for m, vibrating in zip(modules, (s[:, 0] + s[:, 1] > 0).tolist(), strict=True):
            if vibrating != self._vibrating[m]:
                self._switch(m, vibrating)

    def _set_module(self, ctrl: np.ndarray, m: int, left: float, right: float) -> None:
        """Averaged drive of module m: ``drive_twists`` and ``duty_fraction`` for one module.

        Scalar arithmetic in the same order as the numpy functions (equal to the bit;
        tests/models/test_actuation.py checks it).
        """
        dead, span = self.drive.dead_duty, self.drive.calibrated_duty - self.drive.dead_duty
        sl = max(left - dead, 0.0) / span
        sr = max(right - dead, 0.0) / span
        pl, pr, mix = self._p_left, self._p_right, self._p_mixed
        slr = sl * sr
        for i, a in enumerate(self._drive_id_lists[m]):
            ctrl[a] = sl * pl[i] + sr * pr[i] - slr * mix[i]
        vibrating = sl + sr > 0
        if vibrating != self._vibrating[m]:
            self._switch(m, vibrating)

    def _switch(self, m: int, vibrating: bool) -> None:
        """Module m's drag and floor friction for motors on (vibrating) or off."""
        self._vibrating[m] = vibrating
        drag = self._drag_list if vibrating else self._no_drag_list
        gain, bias = self._gain_view, self._bias_view
        for i, a in enumerate(self._drive_id_lists[m]):
            gain[a] = drag[i]
            bias[a] = -drag[i]
        mu = self.drive.vibrating_friction if vibrating else self.kilobot.floor_friction
        friction, factors = self._friction_view, self._friction_factors
        for i, k in enumerate(self._friction_ids[m]):
            friction[k] = mu * factors[i]

    def reset_cache(self) -> None:
        """Forget the last applied duties (after restoring a state): the next apply writes all."""
        self._last_rows = None
        self.writes += 1
        if not self.fidelity.rotors:
            self._vibrating = [None] * self.n_modules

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
        self._noise_rows = self.cycle_noise.tolist()
        self._next_cycle_s = state["next_cycle_s"]
        self.reset_cache()
