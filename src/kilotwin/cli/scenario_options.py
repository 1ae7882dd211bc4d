"""The scenario options shared by ``run``, ``export-fmu`` and others, and their resolution."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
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
from kilotwin.models.checks import ParameterError
from kilotwin.models.fidelity import FIDELITIES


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
        nargs="+",
        metavar="FILE.c",
        help=program_help + " (a folder, or several .c files of one folder, build as one)",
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


def define_flags(defines) -> list[str]:
    """The ``-DNAME=VALUE`` flags of parsed ``--define`` options, in their order."""
    return [f"-D{name}={value}" for name, value in defines or ()]


def defines_given_twice(names: Sequence[str]) -> list[str]:
    """A problem for each ``--define`` name given more than once (run's, tune's)."""
    return [f"--define {n}: given twice" for n in sorted(set(names)) if names.count(n) > 1]


def define_problems(program: str | Path, defines) -> list[str]:
    """Each ``--define`` name given twice, and each that the program (with the headers of
    its folder it includes) never mentions; none of the latter when the program file is
    missing (the build names that)."""
    from kilotwin.controllers.c_build import ProgramBuildError
    from kilotwin.controllers.c_source import (
        ProgramSource,
        ineffective_defines,
        unmentioned_defines,
    )

    names = [name for name, _ in defines or ()]
    twice = defines_given_twice(names)
    if not defines:
        return twice
    try:
        source = ProgramSource.read(program)
    except ProgramBuildError:  # no such file: the build names it
        return twice
    unmentioned = unmentioned_defines(names, source)
    return twice + (unmentioned or ineffective_defines(program, defines))


def program_build_problems(program: str | list[str], cflags: Sequence[str], defines) -> list[str]:
    """Why the C program cannot run in the trials (a ``--define`` it never mentions, or
    it does not build with ``cflags``), found here before any worker starts; the build
    is cached, so the workers load it."""
    from kilotwin.controllers.c_build import ProgramBuildError, build_program

    problems = define_problems(program, defines)
    try:
        build_program(program, cflags)
    except ProgramBuildError as err:
        problems += [f"--program {program}: {p}" for p in err.problems]
    return problems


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
