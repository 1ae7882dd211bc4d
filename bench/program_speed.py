"""Speed of Kilobot C programs in a lattice or a free swarm, on the compiled runtime
(twin/c/runtime.c and window.c call each module's copy) and on the Python runtime.

    python3 bench/program_speed.py [--size 7x7] [--seconds 60] [--repeats 3]
                                   [--programs disperse.c sync_flash.c] [--free] [--calls]

Each case is one straight scenario (``--free``: the same grid with no springs, in an
arena large enough); ``blink_forward.c`` commands what ``open-loop`` does (the same
trajectory, to the bit), so open-loop's line is the cost of the rest of the twin with a
Python controller. Timed: ``Trial.advance`` over the whole duration, CPU time of this
process, best of ``--repeats``, the runtimes interleaved (the machine's speed drifts);
the build (and each program's compile, cached) is done before timing. The two
runtimes' final states are checked equal to the bit.

``--calls`` times single calls into one module's copy instead (from Python, so each
includes a ctypes call; the bare ``kt_tx_period`` is that call alone): an empty guarded
callback (``kt_message_tx_success``: kt_guard.c's guard around it) and a tick that resumes
the program's coroutine (``kt_tick``: the guard and two context switches).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from kilotwin.controllers.c_program import KilobotProgram
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import MotorCalibration
from kilotwin.twin.scenario import LatticeConfig, SuccessConfig, builtin
from kilotwin.twin.trial import Trial

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "kilobot"
SPACING_M = 0.06


def scenario(rows: int, cols: int, seconds: float, free: bool, **changes):
    base = builtin("straight", rows, cols)
    sc = base.replace(duration_s=seconds, success=SuccessConfig(kind="none"), **changes)
    if not free:
        return sc
    side_m = max(2.0, SPACING_M * max(rows, cols) + 0.4)
    return sc.replace(
        lattice=LatticeConfig(rows, cols, links="none"),
        arena=dataclasses.replace(base.arena, size_m=side_m, wall_touch_fails=False),
        start=dataclasses.replace(
            base.start,
            com_xy_m=(side_m / 2, side_m / 2),
            heading_deg=135.0,  # the grid stands axis-aligned (bench/free_swarm.py)
            spacing_m=SPACING_M,
        ),
    )


def timed(sc, compiled: bool) -> tuple[float, float, np.ndarray]:
    """CPU and wall seconds of one trial's advance, and its final qpos."""
    trial = Trial(sc, compiled_runtime=compiled)
    cpu, wall = time.process_time(), time.perf_counter()
    trial.advance(sc.duration_s)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    if compiled and not trial.runtime.compiled:
        raise RuntimeError(f"not compiled: {trial.runtime.compiled_unsupported()}")
    return cpu, wall, trial.world.data.qpos.copy()


EMPTY_LOOP = """#include <kilolib.h>
void setup(void) {}
void loop(void) {}
int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
"""


def time_calls(n_calls: int, repeats: int) -> None:
    """Microseconds per call into one module's copy, best of ``repeats``."""
    folder = Path(tempfile.mkdtemp(prefix="kilotwin-bench-"))
    source = folder / "empty_loop.c"
    source.write_text(EMPTY_LOOP)
    program = KilobotProgram(str(source))
    runtime = FirmwareRuntime([program], [MotorCalibration(80, 75, 90, 85)], rows=1, cols=1, seed=0)
    runtime.advance(0.1, np.zeros((1, 2)))  # setup has run: the coroutine exists
    lib = program._lib
    calls = {
        "kt_tx_period (a bare ctypes call)": lambda k: lib.kt_tx_period(),
        "kt_message_tx_success (an empty guarded callback)": lib.kt_message_tx_success,
        "kt_tick (the guard and the coroutine's two switches)": lib.kt_tick,
    }
    best = dict.fromkeys(calls, float("inf"))
    first = 10  # ticks past setup's, so that each kt_tick resumes the program
    for _ in range(repeats):
        for name, call in calls.items():
            start = time.perf_counter()
            for k in range(first, first + n_calls):
                call(k)
            best[name] = min(best[name], (time.perf_counter() - start) / n_calls * 1e6)
            first += n_calls
    print(f"us per call, best of {repeats} x {n_calls} calls")
    for name, us in best.items():
        print(f"  {name:55s} {us:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="7x7")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--programs", nargs="+", default=["blink_forward.c", "disperse.c", "sync_flash.c"]
    )
    parser.add_argument("--free", action="store_true", help="no springs: a free swarm")
    parser.add_argument("--calls", action="store_true", help="time single calls instead")
    args = parser.parse_args()
    if args.calls:
        time_calls(200_000, args.repeats)
        return
    rows, cols = (int(x) for x in args.size.split("x"))
    kind = "free swarm" if args.free else "lattice"
    print(
        f"{args.size} {kind}, {args.seconds:g} s simulated; Trial.advance CPU s, best of "
        f"{args.repeats} (simulated s per CPU s)"
    )
    print("| controller | Python runtime | compiled runtime | speed-up |\n|---|---|---|---|")
    reference = scenario(rows, cols, args.seconds, args.free, controller="open-loop")
    best = min(timed(reference, False)[0] for _ in range(args.repeats))
    print(f"| open-loop (Python) | {best:.2f} ({args.seconds / best:.0f}x) | - | - |")
    for name in args.programs:
        params = {"program": str(EXAMPLES / name)}
        sc = scenario(
            rows, cols, args.seconds, args.free, controller="program", controller_params=params
        )
        Trial(sc.replace(duration_s=0.1)).advance(0.1)  # the program's build, cached
        times: dict[bool, list[float]] = {False: [], True: []}
        finals = {}
        for _ in range(args.repeats):
            for compiled in (False, True):
                cpu, _, qpos = timed(sc, compiled)
                times[compiled].append(cpu)
                finals[compiled] = qpos
        if not np.array_equal(finals[False], finals[True]):
            raise RuntimeError(f"{name}: the two runtimes ended apart (a bug)")
        py, c = min(times[False]), min(times[True])
        print(
            f"| {name} | {py:.2f} ({args.seconds / py:.0f}x) | {c:.2f} "
            f"({args.seconds / c:.0f}x) | {py / c:.2f} |"
        )


if __name__ == "__main__":
    main()
