"""MuJoCo model and data of one soft robot, behind named accessors.

The world owns the compiled model (compiled through its XML so the saved file
reloads identically), the motor drive of every module, and the health checks
that stop a diverging simulation with a message saying which module, when and
why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from kilotwin.models import names
from kilotwin.models import portable_math as pm
from kilotwin.models.actuation import MotorDrive
from kilotwin.models.drive import DriveParams
from kilotwin.models.drive_aim import HeadingOutOfRange
from kilotwin.models.fidelity import Fidelity
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.lattice import LatticeLayout, compile_model
from kilotwin.models.noise import NoiseParams
from kilotwin.twin.compiled_aim import compiled_headings, use_compiled_aim

# Derived MuJoCo quantities the twin reads between steps (saved with the state).
_KINEMATICS = ("xpos", "xmat", "xquat", "ten_length")
FLOOR_LIFT_LIMIT_M = 0.01  # a module whose centre rises 1 cm has left the floor
SPRING_STRETCH_LIMIT = 3.0  # a helical strip spring stretched past 3x its rest length breaks


class Divergence(RuntimeError):
    """The simulation left its physical domain; carries the module, time and reason."""

    def __init__(self, t_s: float, module_id: int | None, reason: str):
        self.t_s = t_s
        self.module_id = module_id
        self.reason = reason
        where = f"module {module_id}" if module_id is not None else "the model"
        super().__init__(f"simulation diverged at t = {t_s:.3f} s in {where}: {reason}")


@dataclass(frozen=True)
class WorldState:
    """Everything needed to continue the physics bit-identically."""

    physics: np.ndarray
    motors: dict
    duties: np.ndarray
    kinematics: dict  # derived quantities the twin reads (see World.set_state)


class World:
    """A compiled soft robot: positions, headings, springs, duties, stepping."""

    def __init__(
        self,
        spec: mujoco.MjSpec,
        layout: LatticeLayout,
        fidelity: Fidelity,
        kilobot: KilobotParams,
        drive: DriveParams,
        noise: NoiseParams,
        rng: np.random.Generator,
    ):
        self.model, self.xml = compile_model(spec)
        self.data = mujoco.MjData(self.model)
        self.layout = layout
        self.fidelity = fidelity
        self.kilobot = kilobot
        self.n_modules = layout.n_modules
        self.motors = MotorDrive(self.model, self.n_modules, fidelity, kilobot, drive, noise, rng)
        use_compiled_aim(self.motors, self.model, self.data)  # the planar drive's, in C
        body = mujoco.mjtObj.mjOBJ_BODY
        self._bodies = np.array(
            [mujoco.mj_name2id(self.model, body, names.module_body(i)) for i in layout.module_ids()]
        )
        # springs are the first tendons (the planar drive's aim tendons follow them); a
        # welded (rigid) lattice has links but no springs
        tendon = mujoco.mjtObj.mjOBJ_TENDON
        found = [
            (mujoco.mj_name2id(self.model, tendon, names.spring(a, b)), (a, b))
            for a, b, _ in layout.links()
        ]
        springs = [pair for t, pair in found if t >= 0]
        spring_ids = [t for t, _ in found if t >= 0]
        if spring_ids != list(range(len(springs))):  # lengths are read by position below
            raise ValueError(f"the model's springs are not its first tendons: {spring_ids[:5]}")
        self.spring_pairs = springs
        self._duties = np.zeros((self.n_modules, 2))
        self._spring_limit_m = SPRING_STRETCH_LIMIT * kilobot.spring.rest_length_m
        self._rest_z = None
        self._state_sig = mujoco.mjtState.mjSTATE_INTEGRATION
        self._timestep_s = float(self.model.opt.timestep)  # fixed once compiled
        # views into MjData (its buffers live as long as it does): the health check reads them
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        self._ten_length = self.data.ten_length[: len(springs)]  # a view
        # Module bodies are consecutive at the planar and contact levels (one body per
        # module): a view of xpos, no copy. The vibration level nests rotors and leg tips
        # inside each module, so its module bodies are read by index.
        first = int(self._bodies[0])
        if np.array_equal(self._bodies, np.arange(first, first + self.n_modules)):
            self._module_xpos = self.data.xpos[first : first + self.n_modules]
        else:
            self._module_xpos = None
        self._free_joints = fidelity.joints == "free"
        self._headings = compiled_headings(self.data, self._bodies)  # None: NumPy's atan2
        self.motors.aim_now(self.data)
        mujoco.mj_forward(self.model, self.data)
        self._rest_z = self.data.xpos[self._bodies, 2].copy()

    def __setstate__(self, state: dict) -> None:
        """A copy (or an unpickled world) aims in C again, on its own model and data (the
        drive's compiled writer points into the original's, so a copy drops it)."""
        self.__dict__.update(state)
        use_compiled_aim(self.motors, self.model, self.data)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def timestep_s(self) -> float:
        return self._timestep_s

    def module_xy_m(self) -> np.ndarray:
        """(n, 2) module centres in the arena frame, in module-ID order."""
        if self._module_xpos is None:
            return self.data.xpos[self._bodies, :2]  # fancy indexing copies
        return self._module_xpos[:, :2].copy()

    def module_heading_rad(self) -> np.ndarray:
        """(n,) heading of each module's forward axis, in (-pi, pi]."""
        if self._headings is not None:  # the same bits, in C
            return self._headings()
        mats = self.data.xmat[self._bodies]
        return pm.atan2_array(mats[:, 3], mats[:, 0])

    def com_xy_m(self) -> np.ndarray:
        """Centre of the robot: the mean of module positions (spec 2.5)."""
        return self.module_xy_m().mean(axis=0)

    def spring_lengths_m(self) -> np.ndarray:
        """Current length of every spring, in layout.links() order."""
        return self._ten_length.copy()

    def turn_modules(self, deltas_rad: np.ndarray) -> None:
        """Turn each module about its own centre by ``deltas_rad`` (the start misalignment)."""
        model, data = self.model, self.data
        for k, delta in enumerate(np.asarray(deltas_rad, dtype=float)):
            adr = model.jnt_qposadr[model.body_jntadr[self._bodies[k]]]
            if self.fidelity.joints == "planar":
                data.qpos[adr + 2] += delta  # slide x, slide y, hinge yaw
            else:
                sin_h, cos_h = pm.sin_cos(delta / 2)
                turn = np.array([cos_h, 0.0, 0.0, sin_h])
                quat = np.empty(4)
                mujoco.mju_mulQuat(quat, turn, data.qpos[adr + 3 : adr + 7].copy())
                data.qpos[adr + 3 : adr + 7] = quat
        self.motors.aim_now(data)
        mujoco.mj_forward(model, data)

    def set_duties(self, duties: np.ndarray) -> None:
        """PWM duties (n, 2) of every module's left and right motor, from now on."""
        duties = np.array(duties, dtype=float)  # a copy
        if duties.shape == self._duties.shape and duties.tobytes() == self._duties.tobytes():
            return
        self._duties = duties
        self.motors.apply(self.data, self._duties, self.time_s)

    def set_module_duties(self, updates: list[tuple[int, int, int]]) -> None:
        """Duties of some modules, ``(index, left, right)``; the others keep theirs.

        The same as :meth:`set_duties` with those rows changed (nothing when none changes).
        """
        duties = self._duties
        updates = [u for u in updates if duties[u[0], 0] != u[1] or duties[u[0], 1] != u[2]]
        if not updates:
            return
        for m, left, right in updates:
            duties[m, 0] = left
            duties[m, 1] = right
        if not self.motors.apply_modules(self.data, updates, self.time_s):
            self.motors.apply(self.data, self._duties, self.time_s)

    def step_to(self, t_s: float, check_health: bool = True) -> None:
        """Advance the physics to ``t_s`` (rounded to whole steps), then check health.

        The actuation noise is redrawn at each of its period boundaries, so the
        steps are split there. ``check_health=False`` leaves the check to the
        caller (the twin checks before anything reads positions).
        """
        data, motors = self.data, self.motors
        dt = self._timestep_s
        t0 = data.time
        n = round((t_s - t0) / dt)
        while n > 0:
            chunk = n  # split at the motor drive's next noise draw, so that it happens on time
            if (draw_s := motors.next_noise_draw_s) < math.inf:
                chunk = min(n, max(1, round((draw_s - t0) / dt)))
            try:
                motors.step(data, chunk)
            except HeadingOutOfRange as err:  # only a run-away simulation turns a hinge this far
                self.heading_divergence(err)
            n -= chunk
            t0 = data.time
            if motors.noise_due(t0):
                motors.apply(data, self._duties, t0)
        if check_health:
            self.check_health()

    def heading_divergence(self, err: HeadingOutOfRange) -> None:
        """Raise the Divergence of a hinge turned past the drive aim's range: the state's
        own cause first (NaN, a broken spring) if it has one, else the heading."""
        mujoco.mj_fwdPosition(self.model, self.data)  # where it is now, springs included
        self.check_health()
        raise Divergence(self.time_s, err.module_index + 1, str(err)) from err

    def check_health(self) -> None:
        """Raise Divergence for NaN state, a module off the floor or a broken spring."""
        qpos, qvel = self._qpos, self._qvel
        if not math.isfinite(qpos @ qpos + qvel @ qvel):  # NaN or inf anywhere
            raise Divergence(
                self.time_s, self._first_bad_module(), "non-finite position or velocity (NaN/inf)"
            )
        if self._free_joints:
            z = self.data.xpos[self._bodies, 2] - self._rest_z
            if z.max() > FLOOR_LIFT_LIMIT_M:
                k = int(np.argmax(z))
                up_mm = 1e3 * z[k]
                raise Divergence(self.time_s, k + 1, f"left the floor (centre {up_mm:.1f} mm up)")
        if self.spring_pairs:
            lengths = self._ten_length
            if np.maximum.reduce(lengths) > self._spring_limit_m:  # max() without its wrapper
                s = int(np.argmax(lengths))
                a, b = self.spring_pairs[s]
                raise Divergence(
                    self.time_s,
                    a,
                    f"spring {a}-{b} stretched to {100 * lengths[s]:.1f} cm (limit "
                    f"{100 * self._spring_limit_m:.1f} cm)",
                )

    def _first_bad_module(self) -> int | None:
        for k in range(self.n_modules):
            if not np.all(np.isfinite(self.data.xpos[self._bodies[k]])):
                return k + 1
        return None

    def get_state(self) -> WorldState:
        size = mujoco.mj_stateSize(self.model, self._state_sig)
        physics = np.empty(size)
        mujoco.mj_getState(self.model, self.data, physics, self._state_sig)
        return WorldState(
            physics=physics,
            motors=self.motors.get_state(),
            duties=self._duties.copy(),
            kinematics={k: getattr(self.data, k).copy() for k in _KINEMATICS},
        )

    def set_state(self, state: WorldState) -> None:
        mujoco.mj_setState(self.model, self.data, state.physics, self._state_sig)
        self.motors.set_state(state.motors)
        self._duties = state.duties.copy()
        self.motors.apply(self.data, self._duties, self.time_s)
        self.motors.aim_now(self.data)
        mujoco.mj_forward(self.model, self.data)
        # mj_step leaves positions one physics step behind qpos; mj_forward brought them
        # forward, so put back what the saved twin read, for a bit-identical replay.
        for key, value in state.kinematics.items():
            getattr(self.data, key)[...] = value
