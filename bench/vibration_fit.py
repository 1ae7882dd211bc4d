"""Fit the ``vibration`` level's free parameters to the single-module targets.

Wraps the measurement of calibration.measure_motion (through bench/vibration_probe.py's
``measure``, which runs the same SingleModule step for step and adds contact fractions)
on short windows and runs scipy.optimize.differential_evolution over a handful of
parameters against the targets of docs/vibration.md:

  both motors at calibrated_duty: forward 1.0 cm/s, |turn| < 3 deg/s;
  one motor at calibrated_turn_duty: 45 deg/s, pivot on the rear leg of the turning side;
  few airborne steps; forward speed and turn rate unchanged when the timestep halves.

The module is mirror-symmetric, so only the straight and left-only cases are fitted;
the right-only case is checked afterwards. Each evaluation is appended to ``--log``
(JSON lines) so an interrupted search still yields its best point.

Usage (from the repository root):
    python3 bench/vibration_fit.py search --maxiter 6 --popsize 4
    python3 bench/vibration_fit.py duties         # then tune each duty alone (full windows)
    python3 bench/vibration_fit.py check          # the VibrationParams defaults, full windows
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy import optimize

from kilotwin.models.fidelity import get_fidelity
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.vibration import VibrationParams

_PROBE_PATH = Path(__file__).resolve().parent / "vibration_probe.py"
_spec = importlib.util.spec_from_file_location("vibration_probe", _PROBE_PATH)
probe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(probe)

TARGET_FORWARD_M_S = 0.010
TARGET_TURN_DEG_S = 45.0
ECCENTRICITY_M = 0.0005  # fixed; the fit varies the eccentric mass (force ~ m e w^2)

# name, lower, upper (the search space; log10 where the name says so)
SPACE = (
    ("log10_rotor_mass_kg", -4.3, -3.4),
    ("motor_x_m", -0.008, 0.008),
    ("motor_abs_y_m", 0.004, 0.012),
    ("motor_z_m", 0.022, 0.032),
    ("calibrated_duty", 90.0, 255.0),
    ("calibrated_turn_duty", 90.0, 255.0),
    ("floor_friction", 0.20, 0.30),
    ("log10_leg_stiffness_n_per_m", 3.3, 4.7),
    ("rotor_sense", -1.0, 1.0),
)


def params_from_vector(x: np.ndarray) -> tuple[VibrationParams, KilobotParams]:
    """VibrationParams and KilobotParams for a point of SPACE (mirror-symmetric motors).

    The motor named ``left`` (it turns the module left) sits on the right side, y < 0.
    """
    v = dict(zip([s[0] for s in SPACE], (float(a) for a in x), strict=True))
    sense = 1.0 if v["rotor_sense"] >= 0.0 else -1.0
    vib = VibrationParams(
        rotor_mass_kg=10.0 ** v["log10_rotor_mass_kg"],
        rotor_eccentricity_m=ECCENTRICITY_M,
        calibrated_duty=round(v["calibrated_duty"]),
        calibrated_turn_duty=round(v["calibrated_turn_duty"]),
        left_motor_xyz_m=(v["motor_x_m"], -v["motor_abs_y_m"], v["motor_z_m"]),
        right_motor_xyz_m=(v["motor_x_m"], v["motor_abs_y_m"], v["motor_z_m"]),
        left_rotor_axis=(0.0, sense, 0.0),
        right_rotor_axis=(0.0, sense, 0.0),
        leg_stiffness_n_per_m=10.0 ** v["log10_leg_stiffness_n_per_m"],
    )
    return vib, KilobotParams(floor_friction=v["floor_friction"])


def figures(
    vib: VibrationParams,
    kilobot: KilobotParams,
    timestep_s: float | None = None,
    cases: tuple[str, ...] = ("straight", "left"),
    settle_s: float = 0.5,
    window_s: float = 2.0,
) -> dict[str, dict[str, float]]:
    return probe.gait(vib, timestep_s, kilobot, cases, settle_s=settle_s, window_s=window_s)


def pivot_error_m(case: dict[str, float], leg_xy: tuple[float, float]) -> float:
    px, py = case["pivot_body_x_m"], case["pivot_body_y_m"]
    if math.isnan(px):
        return math.inf
    return math.hypot(px - leg_xy[0], py - leg_xy[1])


def cost(r: dict[str, dict[str, float]], kilobot: KilobotParams) -> float:
    """Weighted squared misses of the targets (1 = one tolerance off on one target)."""
    s, left = r["straight"], r["left"]
    leg = kilobot.leg_positions_m()["leg_rear_left"]
    terms = [
        ((s["forward_speed_m_s"] - TARGET_FORWARD_M_S) / (0.1 * TARGET_FORWARD_M_S)) ** 2,
        (s["turn_rate_deg_s"] / 3.0) ** 2,
        ((left["turn_rate_deg_s"] - TARGET_TURN_DEG_S) / (0.1 * TARGET_TURN_DEG_S)) ** 2,
        min(pivot_error_m(left, leg) / 0.006, 3.0) ** 2,
        (max(0.0, -left["forward_speed_m_s"]) / 0.001) ** 2,
        100.0 * (s["airborne_fraction"] + left["airborne_fraction"]),
    ]
    return float(sum(terms))


def convergence_cost(coarse: dict, fine: dict) -> float:
    """Squared relative change (in units of 10 %) of forward speed and turn rate."""
    out = 0.0
    for case, key in (("straight", "forward_speed_m_s"), ("left", "turn_rate_deg_s")):
        a, b = coarse[case][key], fine[case][key]
        out += ((b - a) / max(abs(a), 1e-9) / 0.10) ** 2
    return float(out)


def evaluate(x: np.ndarray, log: Path, gate: float) -> float:
    """Cost at dt; where it is below ``gate``, add the dt / 2 convergence penalty."""
    vib, kb = params_from_vector(x)
    t0 = time.perf_counter()
    try:
        coarse = figures(vib, kb)
    except FloatingPointError:
        return 1e6
    c = cost(coarse, kb)
    fine = None
    if c < gate:
        dt = get_fidelity("vibration").timestep_s
        fine = figures(vib, kb, timestep_s=dt / 2)
        c += convergence_cost(coarse, fine)
    else:
        c += 20.0  # not checked: assume unconverged
    row = {
        "x": [float(a) for a in x],
        "cost": c,
        "coarse": coarse,
        "fine": fine,
        "wall_s": time.perf_counter() - t0,
    }
    with log.open("a") as f:
        f.write(json.dumps(row) + "\n")
    print(f"cost {c:10.2f}  " + _brief(coarse), flush=True)
    return c


def _brief(r: dict[str, dict[str, float]]) -> str:
    s, left = r["straight"], r["left"]
    return (
        f"S fwd {100 * s['forward_speed_m_s']:.2f} cm/s turn {s['turn_rate_deg_s']:.1f} "
        f"air {s['airborne_fraction']:.2f} | L turn {left['turn_rate_deg_s']:.1f} "
        f"fwd {100 * left['forward_speed_m_s']:.2f} pivot ({1000 * left['pivot_body_x_m']:.1f}, "
        f"{1000 * left['pivot_body_y_m']:.1f}) mm air {left['airborne_fraction']:.2f}"
    )


def search(args: argparse.Namespace) -> None:
    log = Path(args.log)
    bounds = [(lo, hi) for _, lo, hi in SPACE]
    result = optimize.differential_evolution(
        evaluate,
        bounds,
        args=(log, args.gate),
        maxiter=args.maxiter,
        popsize=args.popsize,
        seed=args.seed,
        polish=False,
        tol=0.0,
        init="sobol" if args.popsize * len(SPACE) >= 2 else "latinhypercube",
    )
    report(result.x, result.fun)


def report(x: np.ndarray, c: float) -> None:
    vib, kb = params_from_vector(x)
    print("best cost", c)
    named = {name: float(a) for (name, _, _), a in zip(SPACE, x, strict=True)}
    print("best parameters", json.dumps(named))
    print(vib)
    print("floor_friction", kb.floor_friction)


def best_logged(log: Path, rank: int = 0) -> np.ndarray:
    """The point of the ``rank``-th lowest cost in the log (0: the best)."""
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    return np.array(sorted(rows, key=lambda r: r["cost"])[rank]["x"])


def calibrate_duties(args: argparse.Namespace) -> None:
    """Tune each duty alone (the robot's manual calibration), from the defaults or a log point.

    calibrated_duty only changes the straight case and calibrated_turn_duty only the
    one-motor case, so each is a 1-D bounded search (scipy minimize_scalar) on the
    squared miss of its own target, at the full 1 s settle / 4 s window.
    """
    if args.log:
        vib, kb = params_from_vector(best_logged(Path(args.log), args.rank))
    else:
        vib, kb = VibrationParams(), KilobotParams()
    for key, case, target, scale in (
        ("calibrated_duty", "straight", TARGET_FORWARD_M_S, 100.0),
        ("calibrated_turn_duty", "left", TARGET_TURN_DEG_S, 1.0),
    ):
        field = "forward_speed_m_s" if case == "straight" else "turn_rate_deg_s"

        def miss(
            duty: float,
            key: str = key,
            case: str = case,
            field: str = field,
            target: float = target,
            scale: float = scale,
            base: VibrationParams = vib,
        ) -> float:
            trial = dataclasses.replace(base, **{key: round(duty)})
            r = figures(trial, kb, cases=(case,), settle_s=1.0, window_s=4.0)[case]
            print(f"{key} {round(duty)}: {field} {r[field]:.5f}", flush=True)
            return (scale * (r[field] - target)) ** 2

        start = getattr(vib, key)
        lo, hi = max(60.0, start - args.span), min(255.0, start + args.span)
        res = optimize.minimize_scalar(
            miss, bounds=(lo, hi), method="bounded", options={"xatol": 1.0, "maxiter": 10}
        )
        vib = dataclasses.replace(vib, **{key: round(res.x)})
    print(vib)
    print("floor_friction", kb.floor_friction)


def check(args: argparse.Namespace) -> None:
    """Full-window figures of the current defaults at dt and dt / 2 (all three cases)."""
    vib, kb = VibrationParams(), KilobotParams()
    dt = get_fidelity("vibration").timestep_s
    out = {}
    for h in (dt, dt / 2):
        out[f"dt={h:g}"] = figures(
            vib, kb, h, ("straight", "left", "right"), settle_s=1.0, window_s=4.0
        )
    print(json.dumps(out, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("search", help="differential evolution over SPACE")
    s.add_argument("--maxiter", type=int, default=6)
    s.add_argument("--popsize", type=int, default=4)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--gate", type=float, default=30.0, help="cost below which dt/2 is run")
    s.add_argument("--log", default="vibration_fit.jsonl")
    c = sub.add_parser("duties", help="1-D duty calibration from the best logged point")
    c.add_argument("--log", default=None, help="start from a logged point, not the defaults")
    c.add_argument("--span", type=float, default=30.0, help="duty search half-width")
    c.add_argument("--rank", type=int, default=0, help="start from the rank-th best point")
    sub.add_parser("check", help="figures of the VibrationParams defaults")
    args = parser.parse_args()
    {"search": search, "duties": calibrate_duties, "check": check}[args.command](args)


if __name__ == "__main__":
    main()
