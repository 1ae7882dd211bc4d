"""The twin's overhead on top of bare MuJoCo stepping, for one trial (one core).

Runs a trial through ``twin.run.run`` (firmware of every module, IR channel,
tracker, ARK, recorder) and then steps the same compiled model with a bare
``mj_step`` loop for the same simulated time, every motor on. Prints both
real-time factors and their ratio (target <= 1.5 for 7x7 planar).

    python3 bench/twin_overhead.py [--size 7x7] [--seconds 60] [--controller rule]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import mujoco
import numpy as np

from kilotwin.models.calibration import ModuleSetup
from kilotwin.twin.run import Trial, run
from kilotwin.twin.scenario import builtin


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="7x7")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--controller", default="rule")
    parser.add_argument("--fidelity", default="planar")
    parser.add_argument("--profile", action="store_true", help="print the top functions")
    args = parser.parse_args()
    rows, cols = (int(x) for x in args.size.split("x"))
    scenario = builtin("straight", rows, cols).replace(
        controller=args.controller, fidelity=args.fidelity, duration_s=args.seconds
    )
    t0 = time.perf_counter()
    if args.profile:
        prof = cProfile.Profile()
        result = prof.runcall(run, scenario)
        pstats.Stats(prof).sort_stats("tottime").print_stats(12)
    else:
        result = run(scenario)
    twin_s = time.perf_counter() - t0
    sim_s = result.summary["simulated_s"]

    trial = Trial(scenario)
    model, data = trial.world.model, trial.world.data
    duty = ModuleSetup(args.fidelity).calibrated_duty()  # every motor on, as in step_rate.py
    trial.world.set_duties(np.full((trial.world.n_modules, 2), duty))
    steps = round(sim_s / model.opt.timestep)
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, nstep=steps)
    bare_s = time.perf_counter() - t0
    print(f"{args.size} {args.fidelity} {args.controller}, {sim_s:.0f} s simulated")
    print(f"  twin run : {twin_s:7.2f} s wall, {sim_s / twin_s:7.1f}x real time")
    print(f"  bare step: {bare_s:7.2f} s wall, {sim_s / bare_s:7.1f}x real time")
    print(f"  overhead ratio (twin / bare wall time): {twin_s / bare_s:.2f}")


if __name__ == "__main__":
    main()
