"""``kilotwin run`` and ``kilotwin render``: one trial, and the video of a recorded one."""

from __future__ import annotations

import argparse
from pathlib import Path

from kilotwin.cli.arguments import (
    add_command,
    fps,
    output_dir,
    output_file,
    speedup,
)
from kilotwin.cli.scenario_options import (
    add_program_options,
    add_scenario_overrides,
    resolve_scenario,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``run`` and ``render``."""
    _add_run(sub)
    _add_render(sub)


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "run", _run)
    p.add_argument(
        "scenario", metavar="NAME|FILE", help="built-in name (straight, circle, deform) or a file"
    )
    add_scenario_overrides(
        p, "random seed (default: the scenario's, 0)", "time limit (default: the scenario's)"
    )
    add_program_options(
        p,
        "a Kilobot C program (kilolib) to run in every module instead of the controller; "
        "compiled with cc at first use (docs/kilolib.md)",
    )
    p.add_argument(
        "--out", type=output_dir, metavar="DIR", help="output folder (default: runs/SCENARIO)"
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar (a bar over simulated seconds shows on a terminal only, "
        "never in a pipe or a log)",
    )
    p.add_argument(
        "--no-figure",
        action="store_true",
        help="write no trajectory.png (skips matplotlib's import and drawing, about 0.6 s "
        "a run: for scripts and batches that read trajectory.npz)",
    )
    p.add_argument(
        "--check-memory",
        action="store_true",
        help="build the C program with AddressSanitizer and run in a child process that "
        "loads it: an out-of-bounds or freed-memory access ends the trial program-crashed "
        "(exit 3) naming the module, the error and the line; slower (docs/kilolib.md)",
    )


def _run_checking_memory(args: argparse.Namespace) -> int:
    """``run --check-memory``: the same command in a child process that preloads
    AddressSanitizer's runtime (it must come before any instrumented object), whose
    programs are built with it (docs/kilolib.md, "Memory errors"); its exit status."""
    import os
    import subprocess
    import sys

    from kilotwin.controllers.c_build import CHECK_MEMORY_ENV, asan_preload
    from kilotwin.models.checks import ParameterError

    if resolve_scenario(args).controller != "program":
        raise ParameterError(
            [
                "--check-memory: checks a C program's memory; give --program or a scenario "
                "whose controller is program"
            ],
            "run",
        )
    env = dict(os.environ)
    env["LD_PRELOAD"] = " ".join([*asan_preload(), env.get("LD_PRELOAD", "")]).strip()
    # Python leaks by design (no leak check); a report aborts into the twin's guard
    env["ASAN_OPTIONS"] = "detect_leaks=0:abort_on_error=1:" + env.get("ASAN_OPTIONS", "")
    env[CHECK_MEMORY_ENV] = "1"
    code = "import sys; from kilotwin.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args.argv], env=env).returncode


def _run(args: argparse.Namespace) -> int:
    """Run one trial of a scenario.

    Run one trial of a built-in protocol (straight, circle, deform; spec 3) or of a
    scenario file (.toml/.yaml), and write summary.json, trajectory.npz, the resolved
    scenario, the compiled model XML and a PNG of the trajectory to DIR.
    """
    from kilotwin.controllers.c_build import check_memory
    from kilotwin.twin.run import run

    if args.check_memory and not check_memory():
        return _run_checking_memory(args)
    scenario = resolve_scenario(args)
    out = args.out or Path("runs") / scenario.name
    result = run(scenario, out, progress=not args.quiet)
    written = ["summary.json", "trajectory.npz", "trajectory.png", "scenario.json", "model.xml"]
    if args.no_figure:
        written.remove("trajectory.png")
    else:
        from kilotwin.twin.plot import plot_trial  # matplotlib: only where it draws

        plot_trial(result.trajectory, scenario, out / "trajectory.png")
    s = result.summary
    speed = 100 * s["speed_m_s"]
    dist = "n/a" if s["distortion_deg"] is None else f"{s['distortion_deg']:.1f} deg"
    print(f"{s['status']}: {s['message']}")
    print(
        f"speed {speed:.2f} cm/s, final distortion {dist}, simulated {s['simulated_s']:.4g} s "
        f"in {s['wall_s']:.1f} s ({s['real_time_factor']:.0f}x real time)"
    )
    print(f"wrote {out}/{', '.join(written)}")
    return 3 if s["status"] in ("diverged", "program-crashed") else 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "render", _render)
    p.add_argument("dir", type=Path, metavar="DIR", help="a run folder written by `kilotwin run`")
    p.add_argument(
        "--out", type=output_file, required=True, metavar="FILE.mp4", help="output video"
    )
    p.add_argument(
        "--speedup",
        type=speedup,
        default=20.0,
        metavar="FACTOR",
        help="simulated seconds per video second",
    )
    p.add_argument("--fps", type=fps, default=20, metavar="FPS", help="frames per second")


def _render(args: argparse.Namespace) -> int:
    """Render a recorded trial to MP4 (headless).

    Render the trial recorded in DIR (model.xml, trajectory.npz and scenario.json, as
    written by `kilotwin run`) to an MP4, headless: MUJOCO_GL=egl by default (Mesa), or
    osmesa where libosmesa6 is installed. Modules are drawn from above in their
    position-class colours, with the springs, the ARK path, the finish line and the
    simulated time.
    """
    from kilotwin.models.checks import raise_if
    from kilotwin.twin.render import render_trial
    from kilotwin.twin.run import run_folder_problems

    raise_if(run_folder_problems(args.dir), "run folder")
    frames = render_trial(args.dir, args.out, speedup=args.speedup, fps=args.fps)
    print(f"wrote {args.out} ({frames} frames)")
    return 0
