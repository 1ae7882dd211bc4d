"""The whole co-simulation step in C (twin/c/window.c), between the moments Python acts.

Where the firmware runtime runs compiled (twin/compiled_runtime.py), a trial's usual step
(twin/trial.py ``Trial._step_at``: the ticks due, the channel's window at a slot end, the
duty writes, the planar drive's aim, ``mj_step``, the health checks) needs no Python, so
:class:`CompiledWindow` runs step after step of it in one C call, until a tracker sample
is due, the step budget is spent or a step needs Python (the on-air list must grow, an
error must be raised: :class:`Stop`). The noise draws are numpy's own (libnpyrandom, on
the drive's generator). It is equal to the Python path to the bit
(tests/twin/test_compiled_window.py): the same operations in the same order on the same
arrays. ``mj_step`` is MuJoCo's own, taken from the library the Python bindings loaded,
on the bindings' own model and data.
"""

from __future__ import annotations

import ctypes
import enum
import functools
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from kilotwin.controllers.c_build import BASE_FLAGS, build_shared
from kilotwin.models import checks
from kilotwin.models.drive_aim import HeadingOutOfRange
from kilotwin.twin.compiled_aim import AIM_ARRAYS, aim_arrays
from kilotwin.twin.compiled_runtime import _npyrandom, _RtStruct, check_struct_sizes
from kilotwin.twin.world import FLOOR_LIFT_LIMIT_M, World

_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p


class Stop(enum.IntEnum):
    """Why ``win_run`` returned (window.c's W_* codes, in their order)."""

    BUDGET = 0  # the steps asked for are done
    SAMPLE = 1  # the tracker samples now (Python: ARK, stop rules, the record)
    ROOM = 2  # the channel's on-air list needs room: Python takes this step (it grows)
    KERNEL = 3  # the channel refused its input: Python takes this step (and raises)
    INBOX = 4  # a module's inbox is full (error_module): an error
    HEADING = 5  # a hinge past the aim's range (error_module): a divergence
    HEALTH = 6  # a health check may fail: Python checks (and raises)
    SLOT_FULL = 7  # a window's ticks overflow their room (error_module): a bug, raised
    MUJOCO = 8  # mj_step called mju_error (mujoco_error): raised as mujoco.FatalError
    CRASHED = 9  # a module's C program crashed (error_module): raised as ProgramCrashed


class _WinStruct(ctypes.Structure):
    """window.c's win_t, field for field (change both together)."""

    _fields_ = [
        *[
            (name, _i64)
            for name in "n n_springs drive aim free_joints noise_on friction_stride "
            "gain_stride bias_stride".split()
        ],
        *[
            (name, _f64)
            for name in "timestep_s cosim_step_s lift_limit_m spring_limit_m dead_duty "
            "span_duty vibrating_friction floor_friction noise_std noise_period_s".split()
        ],
        *[
            (name, _ptr)
            for name in "mj_step set_log_handler m d bodies rest_z_m act fric_ids fric_factors "
            "p_left p_right p_mixed drag friction gain bias yaw_qpos cos0 sin0 axes wrap rt "
            "duties gains noise bitgen last vibrating".split()
        ],
        *[(name, _f64) for name in ("sample_at_s", "next_draw_s", "chan_time_s")],
        *[(name, _i64) for name in ("chan_busy", "drive_changed", "steps", "error_module", "drew")],
        ("runtime_time_s", _f64),
        ("stats", _i64 * 7),
        ("mujoco_error", ctypes.c_char * 512),
    ]


_MUJOCO_CALLS = ("mj_step", "mju_setLogHandler")  # taken from libmujoco
_STATS = ("offered", "backoffs", "sent", "reached", "collided", "lost", "delivered")


def _mujoco_library() -> Path:
    """The libmujoco the Python bindings loaded (the wheel's own)."""
    folder = Path(mujoco.__file__).parent
    found = sorted(folder.glob("libmujoco.so*")) or sorted(folder.glob("libmujoco*.dylib"))
    if not found:
        raise FileNotFoundError(f"no libmujoco in {folder}")
    return found[0]


@functools.cache
def _library() -> tuple[ctypes.CDLL, dict[str, int]] | None:
    """window.c with runtime.c, channel.c, aim.c and libnpyrandom, compiled (cached by
    content, MuJoCo's version in the key) and loaded, and the addresses of the MuJoCo
    calls it makes; None where
    any part is missing (no compiler, no MuJoCo headers)."""
    twin_c = Path(str(resources.files("kilotwin.twin") / "c"))
    ctrl_c = Path(str(resources.files("kilotwin.controllers") / "c"))
    include = Path(mujoco.__file__).parent / "include"
    npyrandom = _npyrandom()
    if npyrandom is None or not (include / "mujoco" / "mujoco.h").is_file():
        return None
    sources = [twin_c / n for n in ("window.c", "runtime.c", "channel.c", "aim.c")]
    headers = [twin_c / "runtime.h", twin_c / "channel.h", ctrl_c / "portable_math.h"]
    headers += sorted((include / "mujoco").glob("*.h"))
    flags = [*BASE_FLAGS, f"-DKILOTWIN_MUJOCO_VERSION={mujoco.__version__}"]
    try:
        path = build_shared(
            "window",
            [*sources, npyrandom],
            [twin_c, ctrl_c, include],
            headers,
            flags,
            label=sources[0],
        )
        lib = ctypes.CDLL(str(path))
        mj = ctypes.CDLL(str(_mujoco_library()))
    except (checks.ParameterError, OSError):
        return None
    lib.win_run.argtypes = [ctypes.POINTER(_WinStruct), _i64]
    lib.win_run.restype = _i64
    check_struct_sizes(lib.win_struct_sizes, (_WinStruct, _RtStruct), "twin/c/window.c")
    return lib, {name: ctypes.cast(getattr(mj, name), _ptr).value for name in _MUJOCO_CALLS}


def compiled_window_available() -> bool:
    """Whether twin/c/window.c builds and links here."""
    return _library() is not None


class CompiledWindow:
    """window.c's state for one trial's world and runtime (built once; bound per call)."""

    def __init__(self, world: World, runtime, cosim_step_s: float):
        lib, calls = _library()
        self.lib, self.world, self.runtime = lib, world, runtime
        motors, model, n = world.motors, world.model, world.n_modules
        self.n = n
        s = self.struct = _WinStruct()
        s.n, s.n_springs = n, len(world.spring_pairs)
        s.free_joints = world._free_joints
        s.timestep_s, s.cosim_step_s = world.timestep_s, cosim_step_s
        s.lift_limit_m = FLOOR_LIFT_LIMIT_M
        s.spring_limit_m = world._spring_limit_m
        s.mj_step, s.set_log_handler = calls["mj_step"], calls["mju_setLogHandler"]
        s.m, s.d = model._address, world.data._address
        keep = {  # the arrays the pointers point into, alive as long as this
            "bodies": np.ascontiguousarray(world._bodies, dtype=np.int64),
            "rest_z_m": np.ascontiguousarray(world._rest_z, dtype=float),
            "last": np.zeros(2 * n),
            "vibrating": np.full(n, -1, np.int64),
            "noise": np.ones((n, 2)),  # this period's noise, drawn here or taken from Python
        }
        if world.fidelity.rotors:
            s.drive = 1
            keep["act"] = np.ascontiguousarray(motors._motor_ids, dtype=np.int64)
        else:
            s.drive = 0
            keep["act"] = np.ascontiguousarray(motors._drive_ids, dtype=np.int64)
            keep["fric_ids"] = np.ascontiguousarray(motors._friction_ids, dtype=np.int64)
            keep["fric_factors"] = np.array(motors._friction_factors, dtype=float)
            for name in ("p_left", "p_right", "p_mixed", "drag_list"):
                keep[name.removesuffix("_list")] = np.array(getattr(motors, "_" + name), float)
            s.dead_duty = motors.drive.dead_duty
            s.span_duty = motors.drive.calibrated_duty - motors.drive.dead_duty
            s.vibrating_friction = motors.drive.vibrating_friction
            s.floor_friction = motors.kilobot.floor_friction
            views = {
                "friction": motors._friction_view,
                "gain": motors._gain_view,
                "bias": motors._bias_view,
            }
            for name, view in views.items():  # strided views into the model's own arrays
                setattr(s, name, view.ctypes.data)
                setattr(s, name + "_stride", view.strides[0] // view.itemsize)
        aim = motors.aim
        if aim is not None:
            s.aim = 1
            keep.update(zip(AIM_ARRAYS, aim_arrays(aim), strict=True))
        self.keep = keep
        for name, array in keep.items():
            setattr(s, name, array.ctypes.data)
        self._bound: dict[str, object] = {}
        s.gains = self._array_at(motors.motor_gains)
        s.noise_on = motors.noise.actuation_noise_std > 0
        s.noise_std = motors.noise.actuation_noise_std
        s.noise_period_s = motors.noise.actuation_noise_period_s
        self.at = ctypes.byref(s)
        self._writes_seen = -1  # MotorDrive.writes when last and vibrating were taken

    @staticmethod
    def _array_at(array: np.ndarray) -> int:
        if not (array.flags.c_contiguous and array.dtype == np.float64):
            raise TypeError("CompiledWindow: a float64 C-contiguous array is needed")
        return array.ctypes.data

    def _bind(self, s: _WinStruct, sample_at_s: float) -> None:
        """Point the struct at this moment's objects, and take the drive's cache."""
        world, runtime, motors = self.world, self.runtime, self.world.motors
        compiled = runtime._compiled
        channel = runtime.channel
        compiled._bind_channel(channel.kernel_buffers())
        b = self._bound
        if b.get("rt") is not compiled:
            b["rt"] = compiled
            s.rt = ctypes.addressof(compiled.struct)
        if b.get("duties") is not world._duties:
            b["duties"] = world._duties
            s.duties = self._array_at(world._duties)
        if b.get("noise") is not motors.cycle_noise:  # Python drew since (or restored)
            self.keep["noise"][...] = motors.cycle_noise
            b["noise"] = motors.cycle_noise
        if b.get("rng") is not motors.rng.bit_generator:
            b["rng"] = motors.rng.bit_generator
            s.bitgen = motors.rng.bit_generator.ctypes.bit_generator.value
        if self._writes_seen != motors.writes:  # Python wrote them since: take them again
            self.keep["last"][:] = np.array(motors._last_rows, dtype=float).reshape(-1)
            if not world.fidelity.rotors:
                vib = motors._vibrating
                self.keep["vibrating"][:] = [-1 if v is None else int(v) for v in vib]
            self._writes_seen = motors.writes
        s.next_draw_s = motors._next_cycle_s
        s.sample_at_s = sample_at_s
        s.chan_time_s, s.chan_busy = channel.time_s, channel._cbusy

    def _take_back(self, s: _WinStruct) -> None:
        """Hand what the C steps changed to the Python objects that keep it."""
        runtime, motors = self.runtime, self.world.motors
        channel = runtime.channel
        if s.steps or s.runtime_time_s > runtime.state.time_s:
            runtime.state.time_s = s.runtime_time_s
        channel.time_s, channel._cbusy = s.chan_time_s, bool(s.chan_busy)
        motors._next_cycle_s = s.next_draw_s
        if s.drew:  # a new period's noise: Python's copy of it, and its list form
            motors.cycle_noise = self.keep["noise"].copy()
            motors._noise_rows = motors.cycle_noise.tolist()
            self._bound["noise"] = motors.cycle_noise
            s.drew = 0
        stats = list(s.stats)
        if any(stats):
            st = channel.stats
            for name, value in zip(_STATS, stats, strict=True):
                setattr(st, name, getattr(st, name) + value)
            s.stats[:] = [0] * len(_STATS)
        runtime._compiled.take_events()  # C programs' LEDs (the tracker reads them next)
        if s.drive_changed:  # the arrays mirror the lists whole: handed back whole
            keep = self.keep
            motors._last_rows = keep["last"].reshape(-1, 2).tolist()
            if not self.world.fidelity.rotors:
                motors._vibrating = [None if v < 0 else v == 1 for v in keep["vibrating"].tolist()]
            s.drive_changed = 0

    def run(self, max_steps: int, sample_at_s: float) -> tuple[int, Stop]:
        """Up to ``max_steps`` co-simulation steps (the tracker due at ``sample_at_s``, its
        time less its tolerance; sampled by the caller just before): how many ran, and why
        it stopped (:meth:`raise_stop` raises for the stops that are errors)."""
        s = self.struct
        self._bind(s, sample_at_s)
        s.runtime_time_s = self.runtime.state.time_s
        try:
            code = Stop(self.lib.win_run(self.at, max_steps))
        except SystemError as err:  # a Python callback of MuJoCo's (mjcb_*) raised in
            # mj_step, and mju_error ended the steps: that exception, as the bindings raise
            raise (err.__cause__ or err) from None
        finally:
            self._take_back(s)
        return int(s.steps), code

    def raise_stop(self, code: Stop) -> None:
        """Raise what the Python steps raise for ``code`` (a full inbox, a slot overflow,
        a heading past the aim's range); nothing for the other stops."""
        if code is Stop.CRASHED:
            self.runtime._compiled.raise_crash()
        if code is Stop.INBOX:  # runtime.c names the module in its own struct
            m = self.runtime._compiled.struct.error_module
            raise RuntimeError(f"compiled runtime: module {m + 1}'s inbox is full")
        if code is Stop.SLOT_FULL:  # runtime.c's slot room is a bound: a bug if it shows
            m = self.runtime._compiled.struct.error_module
            raise RuntimeError(f"compiled runtime: module {m + 1}'s slot ticks overflow")
        if code is Stop.MUJOCO:  # what the bindings' mj_step raises for it
            raise mujoco.FatalError(self.struct.mujoco_error.decode(errors="replace"))
        if code is Stop.HEADING:
            world, m = self.world, int(self.struct.error_module)
            angle = float(world.data.qpos[self.keep["yaw_qpos"][m]])
            world.heading_divergence(HeadingOutOfRange(m, angle))
