"""The scenario options shared by ``run``, ``export-fmu`` and others, and their resolution."""

from __future__ import annotations

import argparse
from pathlib import Path

from kilotwin.cli.arguments import (
    add_controller_option,
    define_value,
    duration,
    existing_file,
    existing_program,
    seed,
    size,
)
from kilotwin.experiments.program_checks import define_flags, define_problems
from kilotwin.models.checks import ParameterError
from kilotwin.models.fidelity import FIDELITIES

# the options add_scenario_overrides adds (their dests): None each leaves the scenario's value
OVERRIDES = ("size", "fidelity", "controller", "params", "seed", "duration")


def add_scenario_overrides(p: argparse.ArgumentParser, seed_help: str, duration_help: str) -> None:
    """The options :func:`resolve_scenario` applies on top of the scenario (run, export-fmu)."""
    p.add_argument(
        "--size", type=size, metavar="RxC", help="lattice size (default: the scenario's)"
    )
    p.add_argument(
        "--fidelity", choices=sorted(FIDELITIES), help="physics level (default: the scenario's)"
    )
    add_controller_option(p, "the scenario's; rule for the built-ins")
    p.add_argument(
        "--params", type=existing_file, metavar="FILE", help="controller parameter file (TOML/JSON)"
    )
    p.add_argument("--seed", type=seed, metavar="N", help=seed_help)
    p.add_argument("--duration", type=duration, metavar="SECONDS", help=duration_help)


def add_program_options(p: argparse.ArgumentParser, program_help: str) -> None:
    """``--program FILE.c`` and ``--define NAME=VALUE`` (run, reproduce, export-fmu)."""
    p.add_argument(
        "--program",
        type=existing_program,
        action="extend",
        nargs=1,  # one value per --program, so a positional after it stays the scenario
        metavar="FILE.c",
        help=program_help + " (a folder; --program again for more .c files of one folder)",
    )
    p.add_argument(
        "--define",
        dest="defines",
        type=define_value,
        action="append",
        metavar="NAME=VALUE",
        help="build the C program with -DNAME=VALUE (after the scenario's cflags; "
        "repeatable), e.g. the best set of `kilotwin tune --program`",
    )


def program_value(paths) -> str | list[str]:
    """``controller_params.program`` of ``--program``'s values: a path, or a list of them."""
    paths = [str(p) for p in paths]
    return paths[0] if len(paths) == 1 else paths


def resolve_scenario(args: argparse.Namespace):
    """The scenario named or loaded, with the command-line overrides applied."""
    from kilotwin.twin.scenario import BUILTIN, builtin, load_scenario

    if args.scenario in BUILTIN or (
        Path(args.scenario).suffix not in (".toml", ".yaml", ".yml", ".json")
        and not Path(args.scenario).is_file()
        and not Path(args.scenario).is_dir()
    ):
        rows, cols = args.size if args.size else (None, None)
        scenario = builtin(args.scenario, rows, cols)
    else:
        scenario = load_scenario(args.scenario)
        if args.size:
            from dataclasses import replace

            scenario = scenario.replace(
                lattice=replace(scenario.lattice, rows=args.size[0], cols=args.size[1])
            )
    changes = {
        "fidelity": args.fidelity,
        "controller": args.controller,
        "params_file": str(args.params) if args.params else None,
        "seed": args.seed,
        "duration_s": args.duration,
    }
    program = getattr(args, "program", None)
    if program is not None:
        if args.controller:
            raise ParameterError(["--program and --controller: give one"], "options")
        changes["controller"] = "program"
        changes["controller_params"] = {"program": program_value(program)}
    scenario = scenario.replace(**{k: v for k, v in changes.items() if v is not None})
    defines = getattr(args, "defines", None)
    if defines:
        from kilotwin.controllers.c_source import DEFINE_NEEDS_PROGRAM
        from kilotwin.models.checks import raise_if

        if scenario.controller != "program":
            raise ParameterError([DEFINE_NEEDS_PROGRAM.format(scenario.controller)], "options")
        raise_if(define_problems(scenario.controller_params["program"], defines), "options")
        params = dict(scenario.controller_params)
        params["cflags"] = [*params.get("cflags", ()), *define_flags(defines)]
        scenario = scenario.replace(controller_params=params)
    return scenario.validate()
