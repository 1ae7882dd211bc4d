"""Why the vibration level's drive is not a differential drive: rotor locking and resonance.

A lone module, noise off, duties ``d (1 + x)`` left and ``d (1 - x)`` right at the
calibrated straight duty d, measured after a settle: each rotor's mean speed, whether the
two are phase-locked (order parameter R of their phase difference, 1 = locked), the
locked phase, and the module's turn rate and speed. ``--time-constants`` repeats it for
motors with a steeper torque-speed line (a shorter mechanical time constant J w0 / T_stall
gives a larger torque per unit of speed lost, so a rotor resists being pulled into lock).

    python3 bench/vibration_lock.py [--time-constants 0.02 0.002] [--settle 5 --window 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import mujoco
import numpy as np

from kilotwin.models.calibration import ModuleSetup, SingleModule
from kilotwin.models.noise import NoiseParams
from kilotwin.models.vibration import VibrationParams

IMBALANCES = (-0.2, -0.05, -0.01, 0.0, 0.01, 0.05, 0.2, 0.5, 0.9)
SAMPLE_S = 0.05  # the rotor phase difference is sampled this often


def measure(vib: VibrationParams, x: float, settle_s: float, window_s: float, seed: int) -> dict:
    """Rotor speeds (Hz), lock order parameter and phase (deg), turn (deg/s), speed (cm/s)."""
    module = SingleModule(
        ModuleSetup(fidelity="vibration", vibration=vib, pace="arena"), NoiseParams.off(), seed
    )
    duty = vib.calibrated_duty
    duties = (duty * (1 + x), duty * (1 - x))
    model, data = module.model, module.data
    hinges = [
        model.jnt_qposadr[j]
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    module.run(duties, settle_s)
    q0, (xy0, h0), t0 = data.qpos[hinges].copy(), module.pose(), module.t_s
    diffs = []
    for _ in range(round(window_s / SAMPLE_S)):
        module.run(duties, SAMPLE_S, spinup=False)
        diffs.append(data.qpos[hinges[0]] - data.qpos[hinges[1]])
    q1, (xy1, h1), elapsed = data.qpos[hinges].copy(), module.pose(), module.t_s - t0
    order = np.mean(np.exp(1j * np.array(diffs)))
    return {
        "left_hz": (q1[0] - q0[0]) / elapsed / (2 * math.pi),
        "right_hz": (q1[1] - q0[1]) / elapsed / (2 * math.pi),
        "lock_r": float(abs(order)),
        "phase_deg": math.degrees(float(np.angle(order))),
        "turn_deg_s": math.degrees(math.remainder(h1 - h0, 2 * math.pi)) / elapsed,
        "speed_cm_s": 100 * float(np.hypot(*(xy1 - xy0))) / elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-constants", type=float, nargs="+", default=[0.02, 0.002])
    parser.add_argument("--imbalances", type=float, nargs="+", default=list(IMBALANCES))
    parser.add_argument("--settle", type=float, default=5.0)
    parser.add_argument("--window", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(
        "| motor time constant | x | rotor L / R, Hz | lock R | locked phase | turn deg/s "
        "| speed cm/s |\n|---|---|---|---|---|---|---|"
    )
    for tm in args.time_constants:
        vib = dataclasses.replace(VibrationParams(), mechanical_time_constant_s=tm)
        for x in args.imbalances:
            r = measure(vib, x, args.settle, args.window, args.seed)
            phase = f"{r['phase_deg']:+.0f} deg" if r["lock_r"] > 0.9 else "drifts"
            print(
                f"| {1e3 * tm:g} ms | {x:+.2f} | {r['left_hz']:.1f} / {r['right_hz']:.1f} | "
                f"{r['lock_r']:.2f} | {phase} | {r['turn_deg_s']:+.1f} | {r['speed_cm_s']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
