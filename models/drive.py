"""Cycle-averaged drive of the ``contact`` and ``planar`` levels.

A vibrating Kilobot behaves, averaged over the rotor cycle, like a body
dragged towards a drive twist: the body-frame force is C (u_drive - u), with u
the module's twist (forward, lateral, yaw) at its centre. One motor alone
gives a pivot about the rear leg on its side (spec 1.1); both give forward
motion. A module whose motors are off is held by Coulomb friction. The numbers
come from fitting the ``vibration`` level (models/data/drive_fit.json, written by
``kilotwin calibrate --fit``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kilotwin.models import checks
from kilotwin.models.kilobot import KilobotParams

FIT_PATH = Path(__file__).parent / "data" / "drive_fit.json"


@dataclass(frozen=True)
class DriveParams:
    """Averaged drive: free-running twists, drag of a vibrating module, duty mapping."""

    forward_speed_m_s: float = 0.010  # both motors at calibrated duty (spec 1.1)
    forward_yaw_rate_rad_s: float = 0.0  # residual turn with both motors on
    pivot_rate_rad_s: float = math.radians(45.0)  # one motor (spec 1.1)
    drag_forward_n_s_per_m: float = 1.0  # vibrating module: force per speed lost
    drag_lateral_n_s_per_m: float = 1.0
    drag_yaw_n_m_s_per_rad: float = 2.5e-4
    vibrating_friction: float = 0.0  # Coulomb friction left while vibrating
    dead_duty: float = 0.0  # duty below which a motor does not move the module
    calibrated_duty: float = 80.0  # duty of kilo_straight/turn on a calibrated module
    source: str = "defaults"

    def problems(self) -> list[str]:
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields.pop("source")
        signed = {"forward_yaw_rate_rad_s"}
        probs = checks.finite({k: fields[k] for k in signed})
        probs += checks.positive(
            {
                k: fields[k]
                for k in (
                    "forward_speed_m_s",
                    "pivot_rate_rad_s",
                    "drag_forward_n_s_per_m",
                    "drag_lateral_n_s_per_m",
                    "drag_yaw_n_m_s_per_rad",
                    "calibrated_duty",
                )
            }
        )
        probs += checks.non_negative({k: fields[k] for k in ("vibrating_friction", "dead_duty")})
        if not probs and self.dead_duty >= self.calibrated_duty:
            probs.append("dead_duty: must be below calibrated_duty")
        return probs

    @classmethod
    def fitted(cls, fidelity: str) -> DriveParams:
        """The parameters fitted to the vibration level for ``fidelity``, else defaults."""
        if FIT_PATH.exists():
            table = json.loads(FIT_PATH.read_text())
            if fidelity in table:
                return cls(**table[fidelity]["params"])
        return cls()


def duty_fraction(duty: np.ndarray, drive: DriveParams) -> np.ndarray:
    """Drive strength of a motor relative to the calibrated duty (0 when below dead duty)."""
    span = drive.calibrated_duty - drive.dead_duty
    return np.maximum(np.asarray(duty, dtype=float) - drive.dead_duty, 0.0) / span


def pivot_twists(kilobot: KilobotParams, drive: DriveParams) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame twists (v_fwd, v_lat, yaw rate) at the centre for left- and right-only."""
    legs = kilobot.leg_positions_m()
    w = drive.pivot_rate_rad_s
    # rotation at rate w about leg p moves the centre at w x (0 - p) = w (p_y, -p_x)
    lx, ly = legs["leg_rear_left"]
    rx, ry = legs["leg_rear_right"]
    left = np.array([w * ly, -w * lx, w])
    right = np.array([-w * ry, w * rx, -w])
    return left, right


def drive_twists(
    s_left: np.ndarray, s_right: np.ndarray, kilobot: KilobotParams, drive: DriveParams
) -> np.ndarray:
    """(n, 3) drive twists for motor strengths ``s_left``, ``s_right`` (1 = calibrated).

    Bilinear in the two strengths: (1, 0) is the left pivot, (0, 1) the right
    pivot, (1, 1) the forward twist; an imbalance between motors turns the
    module towards the stronger motor, as on the robot.
    """
    p_left, p_right = pivot_twists(kilobot, drive)
    forward = np.array([drive.forward_speed_m_s, 0.0, drive.forward_yaw_rate_rad_s])
    sl = np.asarray(s_left, dtype=float)[:, None]
    sr = np.asarray(s_right, dtype=float)[:, None]
    return sl * p_left + sr * p_right - sl * sr * (p_left + p_right - forward)


def drag_vector(drive: DriveParams) -> np.ndarray:
    """Drag coefficients along (forward, lateral, yaw)."""
    return np.array(
        [drive.drag_forward_n_s_per_m, drive.drag_lateral_n_s_per_m, drive.drag_yaw_n_m_s_per_rad]
    )
