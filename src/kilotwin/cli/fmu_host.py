"""``kilotwin fmu-host``: run an exported FMU in the shipped C host (no Python tricks)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``fmu-host`` subcommand."""
    from kilotwin.cli.arguments import add_command, bounded_int, positive_float
    from kilotwin.cli.arguments import seed as seed_type

    p = add_command(sub, "fmu-host", _host)
    p.add_argument("fmu", type=_fmu_file, metavar="FILE.fmu", help="the FMU")
    p.add_argument(
        "--step", type=positive_float, default=0.5, metavar="SECONDS", help="communication step"
    )
    p.add_argument(
        "--steps", type=bounded_int(0, 1_000_000), default=4, metavar="N", help="steps to do"
    )
    p.add_argument("--seed", type=seed_type, default=0, metavar="N", help="the seed parameter")
    p.add_argument(
        "--output",
        dest="outputs",
        action="append",
        metavar="NAME",
        help="a Real output to print (repeatable; default: com_x_m, com_y_m, heading_rad)",
    )


def _fmu_file(text: str) -> Path:
    """An existing file whose name ends in .fmu."""
    if Path(text).suffix != ".fmu":
        raise argparse.ArgumentTypeError(f"expected a file ending in .fmu, got {text!r}")
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    return Path(text)


def _host(args: argparse.Namespace) -> int:
    """Run an exported FMU in the C host that ships with kilotwin.

    Build (cc, once) and run twin/fmu/c/fmi2_host.c, a plain FMI 2.0 co-simulation
    master in C, on FILE.fmu: seed set, STEPS communication steps, the outputs printed
    after initialisation and after each step, one line each. Nothing of Python is in
    the host (no LD_PRELOAD): the FMU's binary loads the Python it was exported with
    (docs/fmu.md). Exit 1 when a call into the FMU fails (its messages on stderr).
    """
    from kilotwin.twin.fmu.host import DEFAULT_OUTPUTS, run_host

    done = run_host(args.fmu, args.step, args.steps, args.seed, args.outputs or DEFAULT_OUTPUTS)
    print(" ".join(("time_s", *done.names)))
    for row in done.rows:
        print(" ".join(f"{x:.17g}" for x in row))
    if done.stderr:
        print(done.stderr, end="", file=sys.stderr)
    return 0 if done.returncode == 0 else 1
