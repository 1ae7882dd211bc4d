"""``kilotwin reproduce``: the spec 3 experiments at scale."""

from __future__ import annotations

import argparse
import sys

from kilotwin.cli.arguments import (
    add_batch_options,
    add_command,
    add_controller_option,
    add_workers_option,
    count,
    existing_file,
    interrupted,
    non_empty,
    options,
)
from kilotwin.experiments.reproduce.trials import PROTOCOLS


def add_backend_options(p: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--scheduler``: where the trials run (runner.open_backend)."""
    add_workers_option(p)
    p.add_argument(
        "--scheduler",
        type=non_empty,
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://host:8786",
    )


def _sizes(text: str) -> list[tuple[int, int]]:
    from kilotwin.experiments.reproduce.trials import parse_sizes
    from kilotwin.models.checks import ParameterError

    try:
        return parse_sizes(text)
    except ParameterError as err:
        raise argparse.ArgumentTypeError("; ".join(err.problems)) from err


def _variants(text: str) -> list[str]:
    out = [v.strip() for v in text.split(",") if v.strip()]
    if not out:
        raise argparse.ArgumentTypeError("none given")
    return out


def _set(text: str) -> tuple[str, tuple[str, ...]]:
    from kilotwin.experiments.reproduce.trials import parse_set

    try:
        return parse_set(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand and its handler."""
    from kilotwin.cli.scenario_options import add_program_options
    from kilotwin.models.fidelity import FIDELITIES

    defaults = "; ".join(
        f"{p.name}: {', '.join(f'{r}x{c}' for r, c in p.sizes)}, {p.trials} trials"
        + (f" per variant ({', '.join(p.variants)})" if p.variants else "")
        for p in PROTOCOLS.values()
    )
    p = add_command(sub, "reproduce", handle, f"Protocol defaults: {defaults}.")
    p.add_argument(
        "experiment",
        metavar="EXPERIMENT|FILE",
        help=f"a protocol ({', '.join(PROTOCOLS)}) or your own scenario file "
        "(.toml/.yaml/.json: its size, 5 trials unless --trials says)",
    )
    p.add_argument(
        "--trials", type=count, metavar="N", help="trials per size (default: the protocol's)"
    )
    p.add_argument(
        "--sizes",
        type=_sizes,
        metavar="SIZES",
        help="robot sizes: N, N-M or RxC, comma separated, e.g. 1-7 (default: the protocol's)",
    )
    p.add_argument(
        "--variants",
        type=_variants,
        metavar="LIST",
        help="faults and stiffness only, comma separated: faults CONTROLLER-mN (N modules with "
        "motors off) or CONTROLLER-iN (IR off), CONTROLLER rule or rule-leaderless; "
        "stiffness kK (springs of K N/m) or weld",
    )
    p.add_argument(
        "--fidelity",
        choices=sorted(FIDELITIES),
        help="physics level (default: planar; a scenario file's own)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        type=_set,
        action="append",
        metavar="KEY=V1,V2",
        help="set a scenario key (dotted path, docs/scenario.md) in every trial; several "
        "values make a sweep, one variant per value, e.g. lattice.stiffness_n_per_m=0.2,0.6,2 "
        "(repeatable; one key may take several values)",
    )

    add_controller_option(p, "the protocol's")
    add_program_options(
        p,
        "a Kilobot C program to run in every module instead of the controller; it travels "
        "to the workers with the headers of its folder it includes (docs/kilolib.md)",
    )
    p.add_argument("--params", type=existing_file, metavar="FILE", help="controller parameter file")
    add_backend_options(p)
    add_batch_options(
        p,
        "time limit (default: the protocol's)",
        "results folder (default: runs/reproduce/EXPERIMENT)",
    )


def handle(args: argparse.Namespace) -> int:
    """Run an experiment of spec 3 at scale (Dask), with table, figures and report.

    Run every trial of a spec 3 protocol as one Dask task, keep one record per finished
    trial in DIR/trials, rewrite DIR/results.parquet as trials finish, then draw
    DIR/figures and write DIR/report.md. Rerunning the same command skips finished
    trials. Exit code 130 when interrupted.
    """
    from kilotwin.cli.scenario_options import program_value
    from kilotwin.experiments import Interrupted, reproduce, reproduce_settings

    if args.program:  # one path, or a program's several .c files
        args.program = program_value(args.program)
    settings = reproduce_settings(
        args.experiment,
        **options(args, "fidelity", "controller", "params", "program"),
        defines=args.defines or (),
        duration_s=args.duration,
        seed=args.seed,
        sets=args.sets or (),
    )
    run = options(args, "sizes", "trials", "variants", "workers", "scheduler")
    try:
        result = reproduce(settings, args.out, **run, progress=not args.quiet)
    except Interrupted as err:
        return interrupted(err.kept)
    return _said(result)


def _said(result) -> int:
    """Print what a reproduce did (errors on stderr); the exit code (1: some raised)."""
    from kilotwin.experiments.reproduce.figures import figure_count  # drawn: already loaded

    summary, out = result.summary, result.out_dir
    print(
        f"{result.settings.experiment}: {summary.ran} trials run, {summary.skipped} already "
        f"done, {len(result.errors)} raised; {result.successes}/{len(result.records)} "
        f"successful in {out} ({summary.wall_s:.0f} s)"
    )
    count = figure_count(len(result.figures))
    print(f"wrote {result.table}, {result.report}, {count} in {out}/figures")
    for key, last in result.errors.items():
        print(f"  {key} raised: {last}", file=sys.stderr)
    return 1 if result.errors else 0
