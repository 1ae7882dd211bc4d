"""Installed size and start-up time of kilotwin in given virtual environments (issue 18),
and where a short trial's whole-process time goes (issue 28).

    python3 bench/startup_time.py VENV [VENV ...] [--runs 7]
    python3 bench/startup_time.py --phases [--runs 5]     # this interpreter's kilotwin

For each venv: the size of its site-packages (MB), its package count (pip and setuptools
left out), and the median wall and CPU (user + sys) time of `kilotwin --help` and of a
1 s `kilotwin run straight --size 2x2` (import, model build, 1 s simulated, the PNG).
CPU time is the figure to compare on a loaded machine; wall time is printed beside it.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import tempfile
from pathlib import Path


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _size_mb(venv: Path) -> float:
    site = next(venv.glob("lib/python3*/site-packages"))
    return sum(p.stat().st_size for p in site.rglob("*") if p.is_file()) / 2**20


def _packages(venv: Path) -> int:
    out = subprocess.run(
        [venv / "bin" / "python", "-m", "pip", "list", "--format=freeze"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return sum(not line.lower().startswith(("pip==", "setuptools==")) for line in out)


def _time(
    exe: Path, argv: list[str], runs: int, cwd: str, env: dict | None = None
) -> tuple[float, float]:
    walls, cpus = [], []
    for _ in range(runs):
        import time

        t, c = time.perf_counter(), _cpu_s()
        subprocess.run([exe, *argv], check=True, capture_output=True, cwd=cwd, env=env)
        walls.append(time.perf_counter() - t)
        cpus.append(_cpu_s() - c)
    return statistics.median(walls), statistics.median(cpus)


RUN = ["run", "straight", "--size", "2x2", "--duration", "1", "--quiet", "--out", "r"]

# One process doing what `kilotwin run straight --size 2x2 --duration 1` does, step by
# step, printing the CPU seconds (user + sys) of each step as JSON.
_PHASES = r"""
import json, resource, sys
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
marks = [("interpreter", cpu())]
def mark(name):
    marks.append((name, cpu()))
import numpy; mark("numpy")
import mujoco; mark("mujoco")
from kilotwin.cli import build_parser; parser = build_parser(); mark("command line (every group)")
from kilotwin.cli.scenario_options import resolve_scenario
args = parser.parse_args(sys.argv[1:])
scenario = resolve_scenario(args); mark("scenario")
from kilotwin.twin.run import run; mark("twin imports")
from pathlib import Path
result = run(scenario, Path("r")); mark("trial: build, 1 s simulated, record")
from kilotwin.twin.plot import plot_trial
import matplotlib.figure, matplotlib.backends.backend_agg; mark("matplotlib imports")
plot_trial(result.trajectory, scenario, Path("r") / "trajectory.png"); mark("PNG drawn")
children = resource.getrusage(resource.RUSAGE_CHILDREN)
marks.append(("child processes", marks[-1][1] + children.ru_utime + children.ru_stime))
steps = [[b, y - x] for (a, x), (b, y) in zip(marks, marks[1:])]
print(json.dumps([["interpreter start", marks[0][1]], *steps]))
"""


def phases(runs: int, env: dict) -> None:
    """Median CPU seconds of each step of a short trial, this interpreter's kilotwin, with
    MuJoCo's OpenGL set-up as the command skips it (MUJOCO_GL=disable) and as before."""
    import json
    import os
    import sys

    configs = {"MUJOCO_GL=disable (the command)": "disable", "MUJOCO_GL unset (before)": ""}
    got: dict[str, list] = {k: [] for k in configs}
    with tempfile.TemporaryDirectory() as cwd:
        for _ in range(runs):  # alternating, so that the machine's load falls on both
            for label, gl in configs.items():
                out = subprocess.run(
                    [sys.executable, "-c", _PHASES, *RUN[:-2]],
                    capture_output=True,
                    text=True,
                    check=True,
                    cwd=cwd,
                    env={**env, "MUJOCO_GL": gl},
                )
                got[label].append(dict(json.loads(out.stdout.splitlines()[-1])))
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; median of {runs}")
    names = list(got[next(iter(configs))][0])
    print("| step (CPU s) | " + " | ".join(configs) + " |")
    print("|---|" + "---|" * len(configs))
    for name in names:
        cells = [f"{statistics.median(r[name] for r in got[k]):.3f}" for k in configs]
        print(f"| {name} | " + " | ".join(cells) + " |")
    totals = [f"{statistics.median(sum(r.values()) for r in got[k]):.3f}" for k in configs]
    print("| **total** | " + " | ".join(totals) + " |")


def main() -> None:
    import os

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("venvs", nargs="*", type=Path)
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--phases", action="store_true", help="where a short trial's time goes")
    args = parser.parse_args()
    # A process that may not write .pyc files compiles kilotwin's sources every time
    # (0.2 s of CPU for an editable install): time what an ordinary install does.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if args.phases:
        phases(args.runs, env)
        return
    if not args.venvs:
        parser.error("give VENV(s), or --phases")
    print("| venv | site-packages (MB) | packages | --help wall / CPU (s) | run wall / CPU (s) |")
    print("|---|---|---|---|---|")
    times: dict[Path, dict[str, list]] = {v: {"help": [], "run": []} for v in args.venvs}
    with tempfile.TemporaryDirectory() as cwd:
        for _ in range(args.runs):  # the venvs alternate, so that the load falls on each
            for venv in args.venvs:
                exe = venv / "bin" / "kilotwin"
                times[venv]["help"].append(_time(exe, ["--help"], 1, cwd, env))
                times[venv]["run"].append(_time(exe, RUN, 1, cwd, env))
    for venv in args.venvs:
        help_t, run_t = (
            [statistics.median(t[k] for t in times[venv][c]) for k in (0, 1)]
            for c in ("help", "run")
        )
        print(
            f"| {venv.name} | {_size_mb(venv):.0f} | {_packages(venv)} | "
            f"{help_t[0]:.2f} / {help_t[1]:.2f} | {run_t[0]:.2f} / {run_t[1]:.2f} |"
        )
    print(f"load average {os.getloadavg()[0]:.1f}; medians of {args.runs}, venvs alternating")


if __name__ == "__main__":
    main()
