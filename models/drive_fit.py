"""Fit the averaged drive of ``contact`` and ``planar`` to the ``vibration`` level.

The reference is measured on the vibration model: free forward speed, pivot
rates, and the drag of a vibrating module (speed lost per unit load along
each body axis). The target level's DriveParams are then rescaled until the
same measurements on it agree (fixed-point iteration, a few rounds).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from kilotwin.models.calibration import ModuleSetup, measure_motion
from kilotwin.models.drive import FIT_PATH, DriveParams

LOAD_FORCE_N = 0.003  # about the pull of a spring stretched 5 mm (0.6 N/m)
LOAD_TORQUE_N_M = 6e-5  # that force at the anchor radius
LOW_DUTY_FRACTION = 0.7  # second duty for the dead-duty estimate


def measure_drive(setup: ModuleSetup, settle_s: float = 1.0, window_s: float = 4.0) -> dict:
    """Free speeds, pivot rates, drag coefficients and low-duty speed of one level."""
    duty, turn = setup.calibrated_duty(), setup.turn_duty()
    kw = {"settle_s": settle_s, "window_s": window_s}
    free = measure_motion(setup, (duty, duty), **kw)
    left = measure_motion(setup, (turn, 0.0), **kw)
    right = measure_motion(setup, (0.0, turn), **kw)
    pushed = measure_motion(setup, (duty, duty), body_wrench=(-LOAD_FORCE_N, 0, 0), **kw)
    side = measure_motion(setup, (duty, duty), body_wrench=(0, LOAD_FORCE_N, 0), **kw)
    twisted = measure_motion(setup, (duty, duty), body_wrench=(0, 0, LOAD_TORQUE_N_M), **kw)
    low = measure_motion(setup, (LOW_DUTY_FRACTION * duty,) * 2, **kw)

    def ratio(load: float, delta: float) -> float:
        return load / delta if delta > 1e-9 else math.inf

    return {
        "forward_speed_m_s": free.forward_speed_m_s,
        "forward_yaw_rate_rad_s": math.radians(free.turn_rate_deg_s),
        "pivot_rate_rad_s": math.radians(0.5 * (left.turn_rate_deg_s - right.turn_rate_deg_s)),
        "drag_forward_n_s_per_m": ratio(
            LOAD_FORCE_N, free.forward_speed_m_s - pushed.forward_speed_m_s
        ),
        "drag_lateral_n_s_per_m": ratio(
            LOAD_FORCE_N, side.lateral_speed_m_s - free.lateral_speed_m_s
        ),
        "drag_yaw_n_m_s_per_rad": ratio(
            LOAD_TORQUE_N_M, math.radians(twisted.turn_rate_deg_s - free.turn_rate_deg_s)
        ),
        "low_duty_speed_ratio": low.forward_speed_m_s / free.forward_speed_m_s,
        "pivot_left_body_xy_m": left.pivot_body_xy_m,
        "pivot_right_body_xy_m": right.pivot_body_xy_m,
    }


_SCALED = (
    "forward_speed_m_s",
    "pivot_rate_rad_s",
    "drag_forward_n_s_per_m",
    "drag_lateral_n_s_per_m",
    "drag_yaw_n_m_s_per_rad",
)


def initial_guess(reference: dict, calibrated_duty: float) -> DriveParams:
    """DriveParams read directly off the reference measurements."""
    r = reference["low_duty_speed_ratio"]
    low = LOW_DUTY_FRACTION * calibrated_duty
    dead = (low - r * calibrated_duty) / (1.0 - r) if r < 1.0 else 0.0
    dead = min(max(dead, 0.0), 0.9 * calibrated_duty)
    return DriveParams(
        **{k: reference[k] for k in _SCALED},
        forward_yaw_rate_rad_s=reference["forward_yaw_rate_rad_s"],
        dead_duty=dead,
        calibrated_duty=calibrated_duty,
        source="fit to vibration",
    )


def fit_level(fidelity: str, reference: dict, calibrated_duty: float, rounds: int = 3) -> dict:
    """Rescale ``fidelity``'s DriveParams until its measurements match ``reference``."""
    drive = initial_guess(reference, calibrated_duty)
    history = []
    for k_round in range(rounds):
        measured = measure_drive(ModuleSetup(fidelity, drive=drive))
        errors = {k: measured[k] / reference[k] - 1.0 for k in _SCALED}
        history.append(errors)
        if max(abs(e) for e in errors.values()) < 0.01 or k_round == rounds - 1:
            break  # converged, or out of rounds: return the set just measured
        scaled = {k: getattr(drive, k) / (1.0 + errors[k]) for k in _SCALED}
        drive = dataclasses.replace(drive, **scaled)
    return {
        "params": dataclasses.asdict(drive),
        "relative_error_by_round": history,
        "measured": measured,
    }


def fit_all(levels: tuple[str, ...] = ("contact", "planar"), out: Path = FIT_PATH) -> dict:
    """Fit every averaged level to the vibration level and write the table as JSON."""
    reference_setup = ModuleSetup("vibration")
    reference = measure_drive(reference_setup)
    duty = reference_setup.calibrated_duty()
    table = {
        "command": "kilotwin calibrate --fit",
        "reference": {"fidelity": "vibration", "measured": reference},
    }
    for level in levels:
        table[level] = fit_level(level, reference, duty)
    out.write_text(json.dumps(table, indent=2) + "\n")
    return table
