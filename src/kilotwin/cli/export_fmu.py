"""``kilotwin export-fmu``: build the twin as an FMI 2.0 co-simulation FMU (thin)."""

from __future__ import annotations

import argparse
from pathlib import Path


def _fmu_path(text: str) -> Path:
    from kilotwin.cli.arguments import output_file

    if Path(text).suffix != ".fmu":
        raise argparse.ArgumentTypeError(f"expected a file name ending in .fmu, got {text!r}")
    return output_file(text)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export-fmu`` subcommand to the ``kilotwin`` parser."""
    from kilotwin.cli.arguments import add_command
    from kilotwin.cli.scenario_options import add_program_options, add_scenario_overrides

    p = add_command(sub, "export-fmu", _export)
    p.add_argument(
        "--scenario",
        default="circle",
        metavar="NAME|FILE",
        help="built-in protocol (straight, circle, deform) or a scenario file",
    )
    add_scenario_overrides(
        p, "default of the seed parameter", "default experiment stop time (default: the scenario's)"
    )
    p.add_argument(
        "--out",
        type=_fmu_path,
        metavar="FILE.fmu",
        help="the FMU file to write (default: MODEL.fmu, the model named after its scenario, "
        "e.g. kilotwin_circle_3x3_planar_rule.fmu)",
    )
    add_program_options(
        p,
        "a Kilobot C program to run in every module; its source (with the headers of its "
        "folder it includes) goes into the FMU and is compiled with cc where the FMU runs "
        "(docs/kilolib.md)",
    )


def _export(args: argparse.Namespace) -> int:
    """Export the twin as an FMI 2.0 co-simulation FMU.

    Build an FMU (FMI 2.0 co-simulation, PythonFMU) of a scenario: size, fidelity and
    controller are fixed at export; seed, springs, controller thresholds and noise
    levels are FMU parameters. The host needs Python with kilotwin installed; the
    FMU's binary loads it by itself, so a non-Python host needs no LD_PRELOAD
    (`kilotwin fmu-host FILE.fmu` runs it in a C host; docs/fmu.md).
    """
    from fmpy.validation import validate_fmu

    from kilotwin.cli.scenario_options import resolve_scenario
    from kilotwin.controllers.base import absolute_spec
    from kilotwin.twin.fmu.build import export_fmu, model_identifier

    scenario = resolve_scenario(args)
    if scenario.controller != "program":  # a class whose __init__ raises: no FMU written
        from kilotwin.models.checks import raise_if
        from kilotwin.twin.trial import controller_build_problems

        raise_if(controller_build_problems(scenario), "controller")
    # the FMU runs from its own folder: a controller file is named by its absolute path
    scenario = scenario.replace(controller=absolute_spec(scenario.controller))
    notes: list[str] = []
    path = export_fmu(scenario, args.out or Path(f"{model_identifier(scenario)}.fmu"), notes)
    lat = scenario.lattice
    print(
        f"wrote {path}: {scenario.name} {lat.rows}x{lat.cols}, {scenario.fidelity}, "
        f"{scenario.controller}, internal step {scenario.cosim_step_s} s"
    )
    for note in notes:
        print(f"note: {note}")
    problems = validate_fmu(str(path))
    for problem in problems:
        print(f"validation: {problem}")
    return 1 if problems else 0
