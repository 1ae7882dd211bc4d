"""Probe the ``vibration`` level: single-module gait, timestep convergence, creep, step rates.

Usage (from the repository root):
    python3 bench/vibration_probe.py gait            # straight, left, right at calibrated duty
    python3 bench/vibration_probe.py convergence     # the same at dt and dt / 2
    python3 bench/vibration_probe.py creep           # motors off, 5 mN pull
    python3 bench/vibration_probe.py rate            # steps/s and real-time factor, 1x1 and 7x7
Everything is noise-free and deterministic; each gait run simulates settle + window seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import mujoco
import numpy as np

from kilotwin.models import names
from kilotwin.models.calibration import ModuleSetup, SingleModule, motion_between
from kilotwin.models.fidelity import get_fidelity
from kilotwin.models.kilobot import LEG_TIP_NAMES, KilobotParams
from kilotwin.models.lattice import build_lattice, compile_model
from kilotwin.models.noise import NoiseParams
from kilotwin.models.vibration import VibrationParams

SAMPLE_S = 0.05


def single_module(
    vibration: VibrationParams | None = None, timestep_s: float | None = None
) -> mujoco.MjModel:
    """Compiled 1x1 vibration model, optionally with another timestep."""
    level = get_fidelity("vibration")
    if timestep_s is not None:
        level = dataclasses.replace(level, timestep_s=timestep_s)
    model, _ = compile_model(build_lattice(1, 1, level, vibration=vibration))
    return model


def _heading_rad(data: mujoco.MjData, body_id: int) -> float:
    xmat = data.xmat[body_id].reshape(3, 3)
    return math.atan2(xmat[1, 0], xmat[0, 0])


def measure(
    setup: ModuleSetup,
    duty_left: float,
    duty_right: float,
    settle_s: float = 1.0,
    window_s: float = 4.0,
    seed: int = 0,
) -> dict[str, float]:
    """Gait of one module, run exactly as calibration.measure_motion runs it, in more detail.

    The module is calibration.SingleModule (noise off, rotor phases drawn from ``seed``),
    spun up at 255 for 15 ms, settled, then stepped one step at a time over the window.
    Speeds come from net displacement in the heading at the window start (forward,
    lateral); body_forward_speed_m_s is the centre's advance along its own heading,
    sample to sample (the "never backwards" figure during a turn); the turn rate from
    the unwrapped heading change, the pivot from calibration.motion_between; path
    speeds (body centre, each leg tip) from the path sampled every 50 ms; contact
    fractions per step (airborne: no tip touches the floor).
    """
    module = SingleModule(setup, NoiseParams.off(), seed)
    model, data = module.model, module.data
    tips = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, names.module_part(1, t))
        for t in LEG_TIP_NAMES
    ]
    acts = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, names.motor_actuator(1, s))
        for s in ("left", "right")
    ]
    rotor_dofs = [model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in acts]
    duties = (float(duty_left), float(duty_right))
    module.run(duties, settle_s)
    dt = model.opt.timestep
    every = round(SAMPLE_S / dt)
    n_samples = round(window_s / SAMPLE_S)
    centre, tip_xy = [], []
    p0, h0 = module.pose()
    heading, turned = h0, 0.0
    body_forward = 0.0  # path advanced along the current heading, sample to sample
    tip_steps = np.zeros(3)
    airborne_steps = 0
    speed_sum = np.zeros(2)
    for k in range(n_samples + 1):
        centre.append(data.xpos[module.body, :2].copy())
        tip_xy.append(data.geom_xpos[tips, :2].copy())
        xy, h = module.pose()
        if k > 0:
            step = xy - centre[-2]
            mid = heading + 0.5 * math.remainder(h - heading, 2 * math.pi)
            body_forward += math.cos(mid) * step[0] + math.sin(mid) * step[1]
        turned += math.remainder(h - heading, 2 * math.pi)
        heading = h
        if k == n_samples:
            break
        for _ in range(every):
            mujoco.mj_step(model, data)
            speed_sum += data.qvel[rotor_dofs]
            touching = {int(g) for g in data.contact.geom[: data.ncon].ravel()}
            in_contact = [t in touching for t in tips]
            tip_steps += in_contact
            airborne_steps += not any(in_contact)
    p1, _ = module.pose()
    motion = motion_between(p0, h0, p1, h0 + turned, window_s)
    centre_a, tip_a = np.array(centre), np.array(tip_xy)
    n_steps = n_samples * every
    out = {
        "forward_speed_m_s": motion.forward_speed_m_s,
        "lateral_speed_m_s": motion.lateral_speed_m_s,
        "turn_rate_deg_s": motion.turn_rate_deg_s,
        "pivot_body_x_m": math.nan if motion.pivot_body_xy_m is None else motion.pivot_body_xy_m[0],
        "pivot_body_y_m": math.nan if motion.pivot_body_xy_m is None else motion.pivot_body_xy_m[1],
        "body_forward_speed_m_s": body_forward / window_s,
        "centre_path_speed_m_s": float(
            np.linalg.norm(np.diff(centre_a, axis=0), axis=1).sum() / window_s
        ),
        "airborne_fraction": airborne_steps / n_steps,
    }
    tip_path = np.linalg.norm(np.diff(tip_a, axis=0), axis=2).sum(axis=0)
    for name, p, c in zip(LEG_TIP_NAMES, tip_path, tip_steps, strict=True):
        out[f"{name}_path_speed_m_s"] = float(p / window_s)
        out[f"{name}_contact_fraction"] = float(c / n_steps)
    rotor_hz = speed_sum / n_steps / (2 * math.pi)
    out["rotor_left_hz"], out["rotor_right_hz"] = (float(v) for v in rotor_hz)
    return out


def gait(
    vibration: VibrationParams,
    timestep_s: float | None = None,
    kilobot: KilobotParams | None = None,
    cases: tuple[str, ...] = ("straight", "left", "right"),
    **kw: float,
) -> dict[str, dict[str, float]]:
    """Straight (both at calibrated_duty), left-only and right-only (calibrated_turn_duty)."""
    setup = ModuleSetup(
        "vibration", kilobot=kilobot or KilobotParams(), vibration=vibration, timestep_s=timestep_s
    )
    d, t = vibration.calibrated_duty, vibration.calibrated_turn_duty
    duties = {"straight": (d, d), "left": (t, 0), "right": (0, t)}
    return {case: measure(setup, *duties[case], **kw) for case in cases}


def creep(pull_n: float = 0.005, duration_s: float = 2.0) -> dict[str, float]:
    """Motors off, a constant horizontal pull on the module: drift speed after 0.5 s."""
    model = single_module()
    data = mujoco.MjData(model)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names.module_body(1))
    for _ in range(round(0.5 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    x0 = data.xpos[body, :2].copy()
    for _ in range(round(duration_s / model.opt.timestep)):
        data.xfrc_applied[body, 0] = pull_n
        mujoco.mj_step(model, data)
    dx = data.xpos[body, :2] - x0
    return {"pull_n": pull_n, "speed_m_s": float(np.linalg.norm(dx) / duration_s)}


def step_rate(rows: int, cols: int, sim_s: float = 0.5) -> dict[str, float]:
    """Steps per second and real-time factor (one thread), every motor at calibrated duty."""
    model, _ = compile_model(build_lattice(rows, cols, "vibration"))
    data = mujoco.MjData(model)
    data.ctrl[:] = VibrationParams().calibrated_duty
    n = round(sim_s / model.opt.timestep)
    for _ in range(200):
        mujoco.mj_step(model, data)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    return {"steps_per_s": n / wall, "real_time_factor": sim_s / wall}


def main() -> None:
    """Command line: one probe per subcommand, JSON on stdout."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("probe", choices=["gait", "convergence", "creep", "rate"])
    parser.add_argument("--settle", type=float, default=1.0, help="settle time, s")
    parser.add_argument("--window", type=float, default=4.0, help="measurement window, s")
    parser.add_argument("--duty", type=int, default=None, help="override calibrated_duty")
    args = parser.parse_args()
    vib = VibrationParams()
    if args.duty is not None:
        vib = dataclasses.replace(vib, calibrated_duty=args.duty)
    kw = {"settle_s": args.settle, "window_s": args.window}
    if args.probe == "gait":
        result: object = gait(vib, **kw)
    elif args.probe == "convergence":
        dt = get_fidelity("vibration").timestep_s
        result = {f"dt={h:g}": gait(vib, h, **kw) for h in (dt, dt / 2)}
    elif args.probe == "creep":
        result = creep()
    else:
        result = {f"{n}x{n}": step_rate(n, n) for n in (1, 7)}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
