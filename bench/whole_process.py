"""Whole `kilotwin run` process against bare MuJoCo stepping of the same motion (issue 28).

For each size: the command `kilotwin run FILE --quiet` as its own process (imports, model
build, the trial, summary, trajectory and PNG written), timed from outside (wall, and
CPU = user + sys of the process and its children), and a bare ``mj_step`` loop over the
same compiled model that writes what the twin wrote into the model before each step
(bench/twin_overhead.py's replay; its final state is checked equal to the twin's, so
both did the same physics). The ratio whole process / bare stepping is what the twin,
start-up and writing cost on top of the physics (issue 28's target for 7x7 800 s:
<= 1.15).

    python3 bench/whole_process.py                                   # 7x7 straight, 800 s
    python3 bench/whole_process.py --no-figure                       # without the PNG
    python3 bench/whole_process.py --sizes 1,2,3,5,7,10,15,20,30 --duration 10
    python3 bench/whole_process.py --program examples/kilobot/blink_forward.c --sizes 20,30

Sizes above what the straight protocol's start pose takes (8x8) run the same scenario
in a larger arena (--arena-per-module m per module a side), centred, with no finish
line (to the time limit): only the timing is compared there, not the protocol.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from twin_overhead import record_inputs, replay  # noqa: E402  (this folder's bench)

from kilotwin.twin.scenario import ArenaConfig, StartConfig, SuccessConfig, builtin  # noqa: E402


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def scenario_for(
    n: int, duration_s: float, controller: str, arena_per_module_m: float, program: str | None
):
    sc = builtin("straight", n, n).replace(duration_s=duration_s, controller=controller)
    if program is not None:  # every module runs this Kilobot C program
        params = {"program": str(Path(program).resolve())}
        sc = sc.replace(controller="program", controller_params=params)
    if sc.problems():  # too large for the protocol's arena and start: a larger arena
        size = max(2.0, arena_per_module_m * n + 1.0)
        sc = sc.replace(
            arena=ArenaConfig(size_m=size),
            start=StartConfig(com_xy_m=(size / 2, size / 2), heading_deg=sc.start.heading_deg),
            success=SuccessConfig(kind="none"),  # no finish line: runs to the time limit
        )
    return sc


def whole_process(path: Path, cwd: str, *extra: str) -> tuple[float, float, dict]:
    """(wall s, CPU s, summary) of `kilotwin run FILE [extra]` in its own process."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    cmd = [sys.executable, "-m", "kilotwin", "run", str(path), "--quiet", "--out", "r", *extra]
    t, c = time.perf_counter(), _children_cpu_s()
    subprocess.run(cmd, check=True, capture_output=True, cwd=cwd, env=env)
    wall, cpu = time.perf_counter() - t, _children_cpu_s() - c
    return wall, cpu, json.loads((Path(cwd) / "r" / "summary.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="7", help="square sizes, comma-separated")
    parser.add_argument("--duration", type=float, default=800.0, help="time limit (s)")
    parser.add_argument("--controller", default="rule")
    parser.add_argument("--program", help="a Kilobot C program every module runs instead")
    parser.add_argument("--repeats", type=int, default=1, help="median of this many")
    parser.add_argument("--arena-per-module", type=float, default=0.12)
    parser.add_argument(
        "--no-figure", action="store_true", help="time `run --no-figure` (no trajectory.png)"
    )
    args = parser.parse_args()
    extra = ["--no-figure"] if args.no_figure else []
    print(f"command: kilotwin run FILE --quiet {' '.join(extra)}".rstrip())
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(
        "| size | status | simulated s | whole process wall / CPU (s) | of which run() wall "
        "| bare stepping wall / CPU (s) | ratio wall / CPU |"
    )
    print("|---|---|---|---|---|---|---|")
    for n in (int(s) for s in args.sizes.split(",")):
        sc = scenario_for(n, args.duration, args.controller, args.arena_per_module, args.program)
        records, twin_qpos = record_inputs(sc)
        with tempfile.TemporaryDirectory(prefix="whole-process-") as cwd:
            path = Path(cwd) / "scenario.json"
            path.write_text(json.dumps(sc.to_mapping()))
            rows = []
            for _ in range(args.repeats):  # whole, then bare: the load falls on both
                wall, cpu, summary = whole_process(path, cwd, *extra)
                t, c = time.perf_counter(), time.process_time()
                _, qpos = replay(sc, records)
                rows.append(
                    (wall, cpu, summary["wall_s"], time.perf_counter() - t, time.process_time() - c)
                )
                if (qpos != twin_qpos).any():
                    raise SystemExit(f"{n}x{n}: the bare loop did not follow the twin")
        wall, cpu, run_wall, bare_wall, bare_cpu = (
            statistics.median(r[k] for r in rows) for k in range(5)
        )
        print(
            f"| {n}x{n} | {summary['status']} | {summary['simulated_s']:.1f} | "
            f"{wall:.2f} / {cpu:.2f} | {run_wall:.2f} | {bare_wall:.2f} / {bare_cpu:.2f} | "
            f"{wall / bare_wall:.2f} / {cpu / bare_cpu:.2f} |",
            flush=True,
        )
    print(f"load average now {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
