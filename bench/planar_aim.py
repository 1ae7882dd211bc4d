"""The planar drive's cost: aim tendons (what the twin uses) against the site transmission
it replaced, per physics step, on the same lattice with every motor on (one core).

The site variant is the same compiled model with each module's forward and lateral drive
actuator moved back onto its floor-level ``drive`` site (gear along the body's x and y
axes), stepped with a bare ``mj_step``; the tendon variant is stepped as the twin's
Python steps step it (``MotorDrive.step``: the tendons aimed before each step, in C, and
again with the NumPy aim a machine without a C compiler runs; the compiled steps,
twin/c/window.c, make the same C aim before each ``mj_step``, without the Python call).
Each size alternates the three, and keeps the fastest CPU time per step of ``--repeat``
runs of ``--steps`` steps (CPU time: a shared machine's waits do not count).

    python3 bench/planar_aim.py [--sizes 3x3 7x7 15x15 31x33] [--steps 300] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from kilotwin.models import names
from kilotwin.models.actuation import MotorDrive
from kilotwin.models.calibration import ModuleSetup
from kilotwin.models.fidelity import get_fidelity
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.lattice import build_lattice, compile_model
from kilotwin.models.noise import NoiseParams
from kilotwin.twin.compiled_aim import use_compiled_aim


def lattice_spec(rows: int, cols: int, site: bool) -> mujoco.MjSpec:
    """A planar lattice (free modules past 15 x 15: no springs), its drive on the sites
    if ``site``."""
    links = "spring" if rows * cols <= 225 else "none"
    spec = build_lattice(rows, cols, "planar", links=links, spacing_m=0.071)
    if site:
        for k in range(1, rows * cols + 1):
            for axis, gear in (("fwd", [1, 0, 0, 0, 0, 0]), ("lat", [0, 1, 0, 0, 0, 0])):
                act = spec.actuator(names.drive_actuator(k, axis))
                act.trntype = mujoco.mjtTrn.mjTRN_SITE
                act.target = names.module_site(k, "drive")
                act.gear = gear
    return spec


KINDS = ("site", "aim-c", "aim-numpy")  # the site transmission; the tendons aimed in C, NumPy


def driven(rows: int, cols: int, kind: str) -> tuple[MotorDrive, mujoco.MjModel, mujoco.MjData]:
    """The compiled lattice with every motor at the calibrated duty, 50 steps in."""
    model, _ = compile_model(lattice_spec(rows, cols, kind == "site"))
    data = mujoco.MjData(model)
    n, setup = rows * cols, ModuleSetup("planar")
    quiet = NoiseParams(motor_gain_std=0.0, actuation_noise_std=0.0)
    drive = MotorDrive(
        model, n, get_fidelity("planar"), KilobotParams(), setup.drive_params(), quiet,
        np.random.default_rng(0),
    )  # fmt: skip
    if kind == "aim-c" and not use_compiled_aim(drive, model, data):
        raise SystemExit("aim-c needs a C compiler (cc, or $CC)")
    drive.apply(data, np.full((n, 2), setup.calibrated_duty()), 0.0)
    step(drive, model, data, kind, 50)
    return drive, model, data


def step(drive: MotorDrive, model, data, kind: str, steps: int) -> None:
    if kind == "site":
        mujoco.mj_step(model, data, steps)
    else:
        for _ in range(steps):
            drive.step(data, 1)  # one call per step, as the twin's Python steps make


def cpu_per_step_us(variant: tuple, kind: str, steps: int) -> float:
    """CPU microseconds per step of ``steps`` steps of a ``driven`` variant."""
    drive, model, data = variant
    t0 = time.process_time()
    step(drive, model, data, kind, steps)
    return 1e6 * (time.process_time() - t0) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["3x3", "7x7", "15x15", "31x33"])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(
        "| size | site transmission, us/step | aim tendons, C aim | aim tendons, NumPy aim "
        "(no compiler) | speed-up, C aim |"
    )
    print("|---|---|---|---|---|")
    for size in args.sizes:
        rows, cols = (int(x) for x in size.split("x"))
        variants = {kind: driven(rows, cols, kind) for kind in KINDS}
        best = dict.fromkeys(KINDS, np.inf)
        steps = max(10, args.steps * 49 // (rows * cols)) if rows * cols > 49 else args.steps
        for _ in range(args.repeat):
            for kind, variant in variants.items():  # alternated
                best[kind] = min(best[kind], cpu_per_step_us(variant, kind, steps))
        site, aim_c, aim_np = (best[k] for k in KINDS)
        print(
            f"| {size} | {site:.0f} | {aim_c:.0f} | {aim_np:.0f} | {site / aim_c:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
