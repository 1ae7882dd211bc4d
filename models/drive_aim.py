"""Aims each module's planar drive along its heading before every physics step.

At the planar level a module's forward and lateral drive act through two fixed tendons on
its slide joints, ``aim_fwd`` and ``aim_lat``: each coefficient is the heading's direction
(cos h, sin h), or the left one (-sin h, cos h), projected on that slide's world axis,
which is the moment a site transmission at the module's centre had. A fixed tendon's
moment is its own two coefficients, so MuJoCo's transmission costs the same per module at
any lattice size; the site transmission spanned every degree of freedom (its cost grew
with modules x modules: docs/benchmarks.md). The price: the coefficients follow the
heading only if rewritten before each step, from the hinge angle, which
:meth:`DriveAim.write` does with portable sin/cos (the same on every CPU). The heading is
h0 + q: the module's start frame (its body quaternion) turned by its hinge.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from kilotwin.models import names
from kilotwin.models import portable_math as pm

AIM_AXES = ("fwd", "lat")
# Up to this many modules the aim loops over floats, above it works on arrays: the same
# bits (tested); the loop is the cheaper for small lattices, where NumPy's cost per call
# outweighs its work (the no-compiler path only: with one, twin/c/aim.c aims)
_SCALAR_MODULES = 25


class HeadingOutOfRange(ValueError):
    """A hinge angle past what the portable sine takes (+-1e5 rad): a module spinning
    without end, as a diverging simulation does. ``module_index`` is 0-based."""

    def __init__(self, module_index: int, angle_rad: float):
        self.module_index = module_index
        self.angle_rad = angle_rad
        super().__init__(
            f"heading {angle_rad:.3g} rad lies past the drive aim's +-{pm.MAX_ANGLE_RAD:g} rad"
        )


def start_heading_cos_sin(body_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos h0, sin h0) of yaw-only quaternions (w, 0, 0, z): w^2 - z^2 and 2 w z."""
    w, z = body_quat[:, 0], body_quat[:, 3]
    return w * w - z * z, 2.0 * w * z


def aim_coefficients(
    cos0: np.ndarray, sin0: np.ndarray, axes: np.ndarray, sin_q: np.ndarray, cos_q: np.ndarray
) -> tuple[np.ndarray, ...]:
    """(fwd on x, fwd on y, lat on x, lat on y) for headings h0 + q (addition formulas),
    each direction dotted with the slides' world axes ``axes`` (n, 4: x slide's (x, y),
    y slide's (x, y)); element-wise, in twin/c/aim.c's order."""
    c = cos0 * cos_q - sin0 * sin_q
    s = sin0 * cos_q + cos0 * sin_q
    ax0, ax1, ay0, ay1 = axes[:, 0], axes[:, 1], axes[:, 2], axes[:, 3]
    return ax0 * c + ax1 * s, ay0 * c + ay1 * s, ax0 * -s + ax1 * c, ay0 * -s + ay1 * c


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    """The id of the model's object ``name`` of ``kind``; KeyError naming it if it has none
    (mj_name2id's -1 would index the last one)."""
    found = mujoco.mj_name2id(model, kind, name)
    if found < 0:
        raise KeyError(f"model has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return found


@dataclass(frozen=True)
class DriveAim:
    """Where a compiled planar model keeps what aiming reads and writes."""

    yaw_qpos: np.ndarray  # (n,) qpos address of each module's hinge
    cos0: np.ndarray  # (n,) its start heading's cosine and sine
    sin0: np.ndarray
    axes: np.ndarray  # (n, 4) world (x, y) of its x slide, then of its y slide
    wrap: np.ndarray  # (n, 4) wrap_prm addresses: fwd x, fwd y, lat x, lat y

    @classmethod
    def from_model(cls, model: mujoco.MjModel, n_modules: int) -> DriveAim:
        ids = range(1, n_modules + 1)
        joint, body, tendon = (
            mujoco.mjtObj.mjOBJ_JOINT,
            mujoco.mjtObj.mjOBJ_BODY,
            mujoco.mjtObj.mjOBJ_TENDON,
        )
        prefixes = [names.module_prefix(i) for i in ids]
        hinges = [_id(model, joint, p + "yaw") for p in prefixes]
        slides_x = [_id(model, joint, p + "x") for p in prefixes]
        slides_y = [_id(model, joint, p + "y") for p in prefixes]
        bodies = [_id(model, body, names.module_body(i)) for i in ids]
        wrap = []
        for i in ids:
            row = []
            for axis in AIM_AXES:
                adr = int(model.tendon_adr[_id(model, tendon, names.drive_tendon(i, axis))])
                row += [adr, adr + 1]  # the x slide's coefficient, then the y slide's
            wrap.append(row)
        # the slides' world axes as MuJoCo computes them (constant: the hinge turns after)
        scratch = mujoco.MjData(model)
        mujoco.mj_kinematics(model, scratch)
        axes = np.hstack([scratch.xaxis[slides_x, :2], scratch.xaxis[slides_y, :2]])
        cos0, sin0 = start_heading_cos_sin(model.body_quat[bodies])
        return cls(model.jnt_qposadr[hinges].astype(np.int64), cos0, sin0, axes, np.array(wrap))

    def coefficients(self, qpos: np.ndarray) -> tuple[np.ndarray, ...]:
        """The four coefficients of every module for these joint positions."""
        q = qpos[self.yaw_qpos]
        far = np.flatnonzero(np.abs(q) > pm.MAX_ANGLE_RAD)  # NaN is not: it aims NaN
        if far.size:
            raise HeadingOutOfRange(int(far[0]), float(q[far[0]]))
        if len(q) <= _SCALAR_MODULES:  # the same operations on floats (bit-equal, tested)
            pairs = [pm.sin_cos(float(v)) for v in q]
            sin_q = np.array([p[0] for p in pairs])
            cos_q = np.array([p[1] for p in pairs])
        else:
            sin_q, cos_q = pm.sin_cos_array(q)
        return aim_coefficients(self.cos0, self.sin0, self.axes, sin_q, cos_q)

    def write(self, model: mujoco.MjModel, qpos: np.ndarray) -> None:
        """Point every module's drive tendons along its heading for ``qpos``."""
        wrap = model.wrap_prm
        for column, values in enumerate(self.coefficients(qpos)):
            wrap[self.wrap[:, column]] = values

    def step(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        nstep: int,
        write: Callable[[mujoco.MjModel, np.ndarray], None] | None = None,
    ) -> None:
        """``nstep`` physics steps, each with the drive aimed at its starting pose (by
        ``write``, a compiled :meth:`write` of the same bits, where given)."""
        write = write or self.write
        for _ in range(nstep):
            write(model, data.qpos)
            mujoco.mj_step(model, data)
