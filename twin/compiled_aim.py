"""The planar drive's aim (models/drive_aim.py) compiled (twin/c/aim.c), bit-equal; and
the modules' headings the tracker reads.

Aiming runs before every physics step; in NumPy it costs more than the step of a small
lattice (docs/benchmarks.md, "The planar drive's aim tendons": a 3 x 3 step takes 38 us
aimed in NumPy, 12 us in C). Without a C compiler the NumPy aim runs, with the same
results.
"""

from __future__ import annotations

import ctypes
import functools
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from kilotwin.controllers.c_build import BASE_FLAGS, build_shared
from kilotwin.models import checks
from kilotwin.models.actuation import MotorDrive
from kilotwin.models.drive_aim import DriveAim, HeadingOutOfRange


@functools.cache
def _kernel() -> ctypes.CDLL | None:
    """twin/c/aim.c compiled (cached by content) and loaded; None without a compiler."""
    src = Path(str(resources.files("kilotwin.twin") / "c" / "aim.c"))
    header = Path(str(resources.files("kilotwin.controllers") / "c" / "portable_math.h"))
    try:
        path = build_shared("aim", [src], [header.parent], [header], [*BASE_FLAGS], label=src)
        lib = ctypes.CDLL(str(path))
    except (checks.ParameterError, OSError):  # no compiler, no cache folder: NumPy aims
        return None
    lib.aim_write.argtypes = [ctypes.c_int64] + [ctypes.c_void_p] * 7
    lib.aim_write.restype = ctypes.c_int64
    lib.aim_headings.argtypes = [ctypes.c_int64] + [ctypes.c_void_p] * 3
    lib.aim_headings.restype = None
    return lib


AIM_ARRAYS = ("yaw_qpos", "cos0", "sin0", "axes", "wrap")  # aim_write's, in its order


def aim_arrays(aim: DriveAim) -> tuple[np.ndarray, ...]:
    """The aim's arrays as aim.c reads them (C order, int64 addresses, float64 values), in
    ``AIM_ARRAYS`` order; also twin/c/window.c's, which aims with the same function."""
    types = (np.int64, np.float64, np.float64, np.float64, np.int64)
    return tuple(
        np.ascontiguousarray(getattr(aim, name), dtype=t)
        for name, t in zip(AIM_ARRAYS, types, strict=True)
    )


class CompiledAim:
    """``DriveAim.write`` in C for one model and its data: it reads that data's ``qpos``
    and writes that model's ``wrap_prm`` in place (raw pointers, which live as long as
    the two do), and refuses any other model."""

    def __init__(self, lib: ctypes.CDLL, aim: DriveAim, model: mujoco.MjModel, data):
        self._model, self._data, self._write = model, data, lib.aim_write
        self._qpos = data.qpos
        self._keep = aim_arrays(aim)  # the buffers the pointers point into, kept alive
        self._args = (
            len(aim.yaw_qpos),
            data.qpos.ctypes.data,
            *(a.ctypes.data for a in self._keep),
            model.wrap_prm.ctypes.data,
        )

    def __call__(self, model: mujoco.MjModel, qpos: np.ndarray) -> None:
        if model is not self._model:
            raise RuntimeError("CompiledAim: called with another model than its own")
        far = self._write(*self._args)
        if far >= 0:
            raise HeadingOutOfRange(int(far), float(self._qpos[self._keep[0][far]]))


def compiled_writer(aim: DriveAim, model: mujoco.MjModel, data) -> CompiledAim | None:
    """A compiled ``DriveAim.write`` for this model and data (None without a compiler)."""
    lib = _kernel()
    return None if lib is None else CompiledAim(lib, aim, model, data)


def use_compiled_aim(motors: MotorDrive, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """Let ``motors`` aim the planar drive in C for this model and data where it can (the
    twin's World and the bare-stepping benches); whether it does."""
    if motors.aim is None:
        return False
    writer = compiled_writer(motors.aim, model, data)
    motors.use_aim_writer(writer)
    return writer is not None


class CompiledHeadings:
    """``World.module_heading_rad`` in C (atan2 of each module body's x axis, the same bits
    as portable_math's atan2_array) for one data's ``xmat``."""

    def __init__(self, data, bodies: np.ndarray):
        self._data = data  # read through at each call: a copied World reads its own
        self._bodies = np.ascontiguousarray(bodies, dtype=np.int64)
        self._n = len(self._bodies)

    def __call__(self) -> np.ndarray:
        out = np.empty(self._n)
        call = _kernel().aim_headings
        call(self._n, self._data.xmat.ctypes.data, self._bodies.ctypes.data, out.ctypes.data)
        return out


def compiled_headings(data, bodies: np.ndarray) -> CompiledHeadings | None:
    """Module headings in C for this data's module ``bodies`` (None without a compiler)."""
    return None if _kernel() is None else CompiledHeadings(data, bodies)
