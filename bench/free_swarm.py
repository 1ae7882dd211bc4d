"""Real-time factor of a free swarm (issue 29 item 8): N modules, no springs, bodies that
collide, each running a controller through the whole co-simulation (firmware, IR
channel, tracker), at one fidelity level.

The swarm is a square-ish free grid at 6 cm spacing in an arena large enough to hold
it (2 m, or 6 cm per module along a side plus a margin); every module runs
``--controller`` (default ``open-loop``) with default noise. Printed per size: build
time (the Trial: model, firmware, channel), simulated seconds per wall second and per
CPU second of ``Trial.advance``.

    python3 bench/free_swarm.py [--sizes 100 1000] [--sim-s 20] [--fidelity planar] [--timers]

``--timers`` prints, per size, MuJoCo's own stage timers (``data.timer``, ms per call)
and ``mj_transmission`` timed alone: where ``mj_step`` spends its time.
"""

from __future__ import annotations

import argparse
import math
import time

from kilotwin.twin.scenario import ArenaConfig, LatticeConfig, StartConfig, SuccessConfig, builtin
from kilotwin.twin.trial import Trial

SPACING_M = 0.06


def swarm(n: int, fidelity: str, controller: str, sim_s: float):
    """A free grid of about n modules (rows x cols, rows = floor(sqrt n))."""
    rows = max(1, math.isqrt(n))
    cols = math.ceil(n / rows)
    side_m = max(2.0, SPACING_M * max(rows, cols) + 0.4)
    return builtin("straight", 2, 2).replace(
        fidelity=fidelity,
        controller=controller,
        duration_s=sim_s,
        lattice=LatticeConfig(rows, cols, links="none"),
        arena=ArenaConfig(size_m=side_m, wall_touch_fails=False),
        # heading 135 deg: the grid stands axis-aligned (the lattice moves towards its NW)
        start=StartConfig(
            com_xy_m=(side_m / 2, side_m / 2), heading_deg=135.0, spacing_m=SPACING_M
        ),
        success=SuccessConfig(kind="none"),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--sim-s", type=float, default=20.0)
    parser.add_argument("--fidelity", default="planar")
    parser.add_argument("--controller", default="open-loop")
    parser.add_argument("--timers", action="store_true", help="MuJoCo's stage timers too")
    args = parser.parse_args()
    print(
        "| modules | grid | build s | simulated s per wall s | per CPU s |\n|---|---|---|---|---|"
    )
    for n in args.sizes:
        scenario = swarm(n, args.fidelity, args.controller, args.sim_s)
        lat = scenario.lattice
        t0 = time.perf_counter()
        trial = Trial(scenario)
        build_s = time.perf_counter() - t0
        wall0, cpu0 = time.perf_counter(), time.process_time()
        trial.advance(args.sim_s)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        print(
            f"| {lat.rows * lat.cols} | {lat.rows} x {lat.cols} | {build_s:.1f} | "
            f"{args.sim_s / wall:.1f} | {args.sim_s / cpu:.1f} |",
            flush=True,
        )
        if args.timers:
            print(stage_timers(trial.world.model, trial.world.data), flush=True)


def stage_timers(model, data) -> str:
    """MuJoCo's stage timers after the run (ms per call), and mj_transmission alone."""
    import mujoco

    stages = []
    for name in ("STEP", "POS_KINEMATICS", "POS_COLLISION", "CONSTRAINT"):
        timer = data.timer[int(getattr(mujoco.mjtTimer, f"mjTIMER_{name}"))]
        if timer.number:
            stages.append(f"{name.lower()} {1e3 * timer.duration / timer.number:.2f} ms")
    start = time.perf_counter()
    for _ in range(10):
        mujoco.mj_transmission(model, data)
    stages.append(f"mj_transmission alone {1e3 * (time.perf_counter() - start) / 10:.2f} ms")
    return "  " + ", ".join(stages)


if __name__ == "__main__":
    main()
