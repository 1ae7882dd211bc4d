"""The vibration level's drive curve: turn rate and speed against a motor imbalance.

Issue 26 item 3. A lone module, noise off, on the arena floor, duties
``d (1 + x)`` left and ``d (1 - x)`` right at the calibrated straight duty d, and the
two one-motor pivots (the right motor alone, the left motor alone, at the calibrated
turn duty). After a settle (the spin-up and the first gait), the turn rate (deg/s, +
counter-clockwise) and the net speed (cm/s) over a window, and each rotor's mean
speed and whether the rotors are phase-locked (order parameter R > 0.9). Then the
target's checks: the turn monotone from the right pivot through straight to the left
pivot, |turn| < 1 deg/s at x = 0, speed changed by < 10 % by 1 % of imbalance, and
(``--gait``) one straight gait: the speed in 10-20 s and in 100-120 s within 10 %.

    python3 bench/vibration_drive_curve.py [--settle 10 --window 10] [--gait]
        [--gait-seeds 0 1 2] [--gait-only] [--time-constant 0.02] [--speed-scale 1.0 1.0]
        [--leg-stiffness 3200] [--seed 0]

Every figure printed is measured; a check prints PASS or FAIL with its numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import mujoco
import numpy as np

from kilotwin.models.calibration import ModuleSetup, SingleModule
from kilotwin.models.noise import NoiseParams
from kilotwin.models.vibration import VibrationParams

IMBALANCES = (-0.2, -0.05, -0.02, -0.01, 0.0, 0.01, 0.02, 0.05, 0.2)  # docs/vibration.md's
SAMPLE_S = 0.05  # the rotor phase difference and the heading are sampled this often
LOCKED_R = 0.9  # order parameter above which the rotors count as phase-locked


def _hinges(model: mujoco.MjModel) -> list[int]:
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    return [model.jnt_qposadr[j] for j in range(model.njnt) if model.jnt_type[j] == hinge]


def measure(
    vib: VibrationParams,
    duties: tuple[float, float],
    windows_s: list[tuple[float, float]],
    seed: int,
) -> list[dict]:
    """Per window (start, end) after the spin-up: turn deg/s, speed cm/s, rotor Hz, lock R."""
    module = SingleModule(
        ModuleSetup(fidelity="vibration", vibration=vib, pace="arena"), NoiseParams.off(), seed
    )
    data, hinges = module.data, _hinges(module.model)
    results, first = [], True
    for start, end in windows_s:
        if module.t_s < start - 1e-12:
            module.run(duties, start - module.t_s, spinup=first)
            first = False
        (xy0, heading), q0, t0 = module.pose(), data.qpos[hinges].copy(), module.t_s
        turned, diffs = 0.0, []
        while module.t_s < end - 1e-12:
            module.run(duties, min(SAMPLE_S, end - module.t_s), spinup=first)
            first = False
            _, h = module.pose()
            turned += math.remainder(h - heading, 2 * math.pi)
            heading = h
            diffs.append(data.qpos[hinges[0]] - data.qpos[hinges[1]])
        xy1, elapsed = module.pose()[0], module.t_s - t0
        q1 = data.qpos[hinges]
        order = np.mean(np.exp(1j * np.array(diffs)))
        results.append(
            {
                "turn_deg_s": math.degrees(turned) / elapsed,
                "speed_cm_s": 100 * float(np.hypot(*(xy1 - xy0))) / elapsed,
                "left_hz": (q1[0] - q0[0]) / elapsed / (2 * math.pi),
                "right_hz": (q1[1] - q0[1]) / elapsed / (2 * math.pi),
                "lock_r": float(abs(order)),
            }
        )
    return results


def cases(vib: VibrationParams, imbalances: list[float]) -> list[tuple[str, tuple[float, float]]]:
    """(label, (left, right) duties) from the right pivot to the left pivot."""
    d, turn = float(vib.calibrated_duty), float(vib.calibrated_turn_duty)
    rows = [("right alone", (0.0, turn))]
    rows += [(f"x {x:+.2f}", (d * (1 + x), d * (1 - x))) for x in sorted(imbalances)]
    return [*rows, ("left alone", (turn, 0.0))]


def checks(curve: list[tuple[str, dict]], imbalances: list[float]) -> list[str]:
    """The target's checks on a measured curve, each PASS or FAIL with its figures."""
    turns = [r["turn_deg_s"] for _, r in curve]
    steps = np.diff(turns)
    lines = [
        f"{'PASS' if np.all(steps > 0) else 'FAIL'}: turn rising from the right pivot to the "
        f"left pivot (steps {', '.join(f'{s:+.1f}' for s in steps)} deg/s)"
    ]
    by_x = {float(label.split()[1]): r for label, r in curve if label.startswith("x ")}
    if 0.0 in by_x:
        t0 = by_x[0.0]["turn_deg_s"]
        lines.append(f"{'PASS' if abs(t0) < 1.0 else 'FAIL'}: |turn| at x = 0 is {abs(t0):.2f}")
        v0 = by_x[0.0]["speed_cm_s"]
        for x in (-0.01, 0.01):
            if x in by_x:
                change = by_x[x]["speed_cm_s"] / v0 - 1
                verdict = "PASS" if abs(change) < 0.1 else "FAIL"
                lines.append(f"{verdict}: speed at x = {x:+.2f} changes by {100 * change:+.1f} %")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--imbalances", type=float, nargs="+", default=list(IMBALANCES))
    parser.add_argument("--settle", type=float, default=10.0)
    parser.add_argument("--window", type=float, default=10.0)
    parser.add_argument("--gait", action="store_true", help="x = 0: speed in 10-20 s, 100-120 s")
    parser.add_argument("--gait-seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--gait-only", action="store_true", help="skip the curve")
    parser.add_argument("--time-constant", type=float, default=None)
    parser.add_argument("--speed-scale", type=float, nargs=2, default=None)
    parser.add_argument("--leg-stiffness", type=float, default=None, help="N/m per leg")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    vib = VibrationParams()
    if args.time_constant is not None:
        vib = dataclasses.replace(vib, mechanical_time_constant_s=args.time_constant)
    if args.speed_scale is not None:
        vib = dataclasses.replace(vib, motor_speed_scale=tuple(args.speed_scale))
    if args.leg_stiffness is not None:
        vib = dataclasses.replace(vib, leg_stiffness_n_per_m=args.leg_stiffness)
    print(
        f"legs {vib.leg_stiffness_n_per_m:g} N/m, motor time constant "
        f"{1e3 * vib.mechanical_time_constant_s:g} ms, speed scale "
        f"{vib.motor_speed_scale}, seed {args.seed}, window {args.settle:g}-"
        f"{args.settle + args.window:g} s\n"
        "| case | duties L / R | turn deg/s | speed cm/s | rotor L / R Hz | lock R | wall s |\n"
        "|---|---|---|---|---|---|---|"
    )
    curve = []
    for label, duties in [] if args.gait_only else cases(vib, args.imbalances):
        t = time.perf_counter()
        [r] = measure(vib, duties, [(args.settle, args.settle + args.window)], args.seed)
        curve.append((label, r))
        print(
            f"| {label} | {duties[0]:.1f} / {duties[1]:.1f} | {r['turn_deg_s']:+.2f} | "
            f"{r['speed_cm_s']:.3f} | {r['left_hz']:.1f} / {r['right_hz']:.1f} | "
            f"{r['lock_r']:.2f} | {time.perf_counter() - t:.0f} |",
            flush=True,
        )
    for line in checks(curve, args.imbalances) if curve else []:
        print(line)
    d = float(vib.calibrated_duty)
    for seed in args.gait_seeds if args.gait or args.gait_only else []:
        early, late = measure(vib, (d, d), [(10.0, 20.0), (100.0, 120.0)], seed)
        change = late["speed_cm_s"] / early["speed_cm_s"] - 1
        print(
            f"{'PASS' if abs(change) < 0.1 else 'FAIL'}: one straight gait, seed {seed}: "
            f"{early['speed_cm_s']:.3f} cm/s in 10-20 s, {late['speed_cm_s']:.3f} in 100-120 s "
            f"({100 * change:+.1f} %), turn {early['turn_deg_s']:+.2f} / {late['turn_deg_s']:+.2f}"
            " deg/s",
            flush=True,
        )


if __name__ == "__main__":
    main()
