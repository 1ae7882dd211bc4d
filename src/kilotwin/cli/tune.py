"""``kilotwin tune``: Optuna over the rule thresholds, or a C program's constants, on Dask."""

from __future__ import annotations

import argparse

from kilotwin.cli import arguments
from kilotwin.cli.reproduce import add_backend_options
from kilotwin.models.fidelity import FIDELITIES

# The study's valued options: flag, type, default, metavar, help.
STUDY_OPTIONS = (
    ("--trials", arguments.count, 40, "N", "trials in the study"),
    ("--seeds-per-trial", arguments.count, 2, "N", "twin runs per trial"),
    (
        "--storage",
        arguments.non_empty,
        None,
        "FILE|URL",
        "journal file path or Optuna storage URL (default: DIR/study.journal)",
    ),
    (
        "--study",
        arguments.name_text,
        None,
        "NAME",
        "study name (default: SCENARIO-RxC, -multi appended)",
    ),
    ("--seed-params", arguments.existing_file, None, "FILE", "a set to enqueue (analysis')"),
    (
        "--holdout-seeds",
        arguments.optional_count,
        5,
        "N",
        "fresh seeds for best vs published vs seed set in the report (0: skip)",
    ),
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand and its handler."""
    p = arguments.add_command(sub, "tune", handle)
    p.add_argument(
        "--scenario", required=True, metavar="NAME|FILE", help="straight, deform, circle or a file"
    )
    p.add_argument("--size", type=arguments.size, default="3x3", metavar="RxC", help="lattice size")
    p.add_argument(
        "--fidelity", choices=sorted(FIDELITIES), help="physics level (default: the scenario's)"
    )
    arguments.add_controller_option(p, "the scenario's; it must take RuleParams")
    p.add_argument(
        "--program",
        type=arguments.existing_program,
        metavar="FILE.c",
        help="tune a Kilobot C program instead (with the headers of its folder it includes): "
        "its constants given by --define (docs/kilolib.md)",
    )
    p.add_argument(
        "--define",
        dest="defines",
        type=arguments.define_range,
        action="append",
        metavar="NAME=LOW:HIGH[:int]",
        help="with --program: search the preprocessor constant NAME in [LOW, HIGH], each trial "
        "built with -DNAME=value (a float; :int for whole numbers); repeatable",
    )
    for flag, kind, default, metavar, text in STUDY_OPTIONS:
        p.add_argument(flag, type=kind, default=default, metavar=metavar, help=text)
    p.add_argument(
        "--multi-objective",
        action="store_true",
        help="minimise shortfall, lateral deviation and shape error separately",
    )
    add_backend_options(p)
    arguments.add_batch_options(
        p, "time limit (default: the scenario's)", "output folder (default: runs/tune/STUDY)"
    )


def handle(args: argparse.Namespace) -> int:
    """Tune the rule controller's thresholds, or a C program's constants, with Optuna.

    An Optuna study over the rule controller's thresholds (spec 2.3) and, for a scenario
    with a deformation event, alpha and the 2.4 band, each bounded by the analysis;
    every trial runs the twin on K seeds as Dask tasks. The study lives in
    DIR/study.journal (or --storage) and resumes when the command is run again; the
    first trials are the published set and --seed-params. Writes DIR/best_params.toml
    (load it with --params) and DIR/report.md. With --program FILE.c and --define
    NAME=LOW:HIGH[:int] it searches the program's preprocessor constants instead, each
    trial built with -DNAME=value; best_params.toml then holds the program and its cflags,
    and the command prints the `kilotwin run ... --program ... --define ...` that reruns it.

    Run (or resume) the study, then write the best set and the report; 130 if interrupted.
    """
    from kilotwin.experiments import Interrupted, tune

    run = arguments.options(args, "out", "workers", "scheduler")
    try:
        result = tune(_settings(args), run.pop("out"), **run, progress=not args.quiet)
    except Interrupted as err:
        return arguments.interrupted(err.kept)
    return _said(result)


def _settings(args: argparse.Namespace):
    """The TuneSettings of the parsed options."""
    from kilotwin.experiments import TuneSettings

    return TuneSettings(
        **arguments.options(
            args, "scenario", "size", "fidelity", "controller", "program", "trials"
        ),
        **arguments.options(args, "seeds_per_trial", "storage", "study", "seed_params", "seed"),
        **arguments.options(args, "multi_objective", "holdout_seeds"),
        defines=tuple(args.defines or ()),
        duration_s=args.duration,
    )


def _said(result) -> int:
    """Print what the study did and its best set; the exit code (1: some trials raised)."""
    summary = result.summary
    print(
        f"{result.study_name}: {summary.ran} trials run, {summary.infeasible} infeasible, "
        f"{summary.errors} raised, {summary.before} done before"
    )
    if result.best is not None:
        print(f"best: trial {result.best.number}, loss {result.best_loss:.4f}")
        print(f"wrote {result.best_path}, {result.report}")
        print(f"rerun: {result.rerun}")
    return 1 if summary.errors else 0
