"""``kilotwin reproduce``: the spec 3 experiments at scale."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from kilotwin.cli.arguments import (
    add_command,
    add_controller_option,
    add_workers_option,
    count,
    duration,
    existing_file,
    interrupted,
    non_empty,
    output_dir,
    seed,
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


def backend_argv(args: argparse.Namespace) -> list[str]:
    """The backend options as given, for the canonical command."""
    return ["--scheduler", args.scheduler] if args.scheduler else ["--workers", str(args.workers)]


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


def _experiment(text: str) -> dict:
    """Settings fields for a protocol name or a scenario file."""
    from kilotwin.experiments.reproduce.trials import experiment_name
    from kilotwin.models import checks
    from kilotwin.twin.scenario import SCENARIO_SUFFIXES

    if text in PROTOCOLS:
        return {"experiment": text}
    path = Path(text)
    if path.suffix in SCENARIO_SUFFIXES and path.is_file():
        try:
            scenario_text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise checks.ParameterError(
                [f"experiment: {text} is not readable as UTF-8 text ({err})"], "reproduce"
            ) from err
        return {
            "experiment": experiment_name(text),
            "scenario_file": text,
            "scenario_text": scenario_text,
        }
    raise checks.ParameterError(
        [
            f"experiment: {text!r} is neither a protocol{checks.suggest(text, PROTOCOLS)} "
            f"({', '.join(PROTOCOLS)}) nor a scenario file (.toml, .yaml, .yml, .json)"
        ],
        "reproduce",
    )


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
    p.add_argument(
        "--duration",
        type=duration,
        metavar="SECONDS",
        help="time limit (default: the protocol's)",
    )
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="base seed")
    add_backend_options(p)
    p.add_argument(
        "--out",
        type=output_dir,
        metavar="DIR",
        help="results folder (default: runs/reproduce/EXPERIMENT)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def canonical_command(
    args: argparse.Namespace,
    sizes: list[tuple[int, int]],
    trials: int,
    variants: list[str] | None = None,
) -> str:
    """The command with every result-changing option spelled out."""
    argv = ["kilotwin", "reproduce", args.experiment, "--trials", str(trials)]
    argv += ["--sizes", ",".join(f"{r}x{c}" for r, c in sizes)]
    if variants:
        argv += ["--variants", ",".join(variants)]
    if args.fidelity:
        argv += ["--fidelity", args.fidelity]
    for key, values in args.sets or []:
        argv += ["--set", f"{key}={','.join(values)}"]
    if args.controller:
        argv += ["--controller", args.controller]
    if args.params:
        argv += ["--params", str(args.params)]
    if args.program:
        argv += ["--program", *map(str, args.program)]
    for name, value in args.defines or ():
        argv += ["--define", f"{name}={value}"]
    if args.duration:
        argv += ["--duration", f"{args.duration:g}"]
    argv += ["--seed", str(args.seed)]
    argv += backend_argv(args)
    return shlex.join([*argv, "--out", str(args.out)])


def handle(args: argparse.Namespace) -> int:
    """Run an experiment of spec 3 at scale (Dask), with table, figures and report.

    Run every trial of a spec 3 protocol as one Dask task, keep one record per finished
    trial in DIR/trials, rewrite DIR/results.parquet as trials finish, then draw
    DIR/figures and write DIR/report.md. Rerunning the same command skips finished
    trials. Exit code 130 when interrupted.
    """
    import importlib

    from kilotwin.cli.scenario_options import define_flags, program_build_problems, program_value
    from kilotwin.controllers.c_source import ProgramSource
    from kilotwin.experiments.reproduce import figures, report, results, runner
    from kilotwin.experiments.reproduce.trials import Settings, plan
    from kilotwin.models import checks

    # a missing 'reproduce' extra fails here, before anything is written
    for module in ("pyarrow", *(("distributed",) if args.workers or args.scheduler else ())):
        importlib.import_module(module)

    if args.scheduler:  # one that does not answer is refused within the promised time
        checks.raise_if(runner.scheduler_problems(args.scheduler), "backend")
    chosen = _experiment(args.experiment)
    args.out = args.out or Path("runs") / "reproduce" / chosen["experiment"]
    file_fidelity = args.fidelity if "scenario_file" in chosen else args.fidelity or "planar"
    program = ProgramSource.read(program_value(args.program)) if args.program else None
    settings = Settings(
        **chosen,
        sets=tuple(args.sets or ()),
        fidelity=file_fidelity,
        controller=args.controller,
        params_file=str(args.params) if args.params else None,
        params_text=args.params.read_text() if args.params else None,
        duration_s=args.duration,
        base_seed=args.seed,
        program_file=program.path if program else None,
        program_text=program.text if program else None,
        program_headers=program.headers if program else (),
        program_cflags=tuple(define_flags(args.defines)),
    ).validate()
    proto = settings.protocol
    checks.raise_if(proto.check_variants(args.variants or []), "experiment")
    sizes = args.sizes or list(proto.sizes)
    trials = args.trials or proto.trials
    variants = proto.sort_variants(args.variants or proto.variants)
    specs = plan(settings, sizes, trials, args.variants or None)
    if specs:  # fail on a bad controller, parameter file or variant before starting a cluster
        from kilotwin.experiments.reproduce.trials import scenario_for
        from kilotwin.models.checks import ParameterError, raise_if

        problems: list[str] = []
        from kilotwin.twin.trial import controller_build_problems

        built: set[tuple[str, tuple[str, ...]]] = set()  # each program and flags, built once
        made: set[tuple] = set()  # each controller, parameter file and parameters, made once
        for spec in {(s.size, s.variant): s for s in specs}.values():
            try:
                scenario = scenario_for(spec, settings)
            except ParameterError as err:  # every size and variant's problems, at once
                problems += [p for p in err.problems if p not in problems]
                continue
            if scenario.controller == "program":  # --program's or the scenario file's
                params = scenario.controller_params
                program = (params["program"], tuple(params.get("cflags", ())))
                if repr(program) not in built:  # a program of several files is a list
                    built.add(repr(program))
                    problems += program_build_problems(*program, args.defines)
            else:  # one module's controller, made once per kind: a class that raises
                kind = (scenario.controller, scenario.params_file, repr(scenario.controller_params))
                if kind not in made:
                    made.add(kind)
                    problems += [
                        p for p in controller_build_problems(scenario) if p not in problems
                    ]
        raise_if(problems, "experiment")
    try:
        with runner.open_backend(args.workers, args.scheduler) as backend:
            summary = runner.reproduce(settings, specs, args.out, backend, progress=not args.quiet)
    except KeyboardInterrupt:
        return interrupted(f"{len(results.load_records(args.out))} trials recorded in {args.out}")
    records = runner.records_for(args.out)
    drawn = figures.draw(args.out, settings.experiment, records, builtin=settings.builtin)
    errors = runner.error_keys(args.out)
    path = report.write_report(
        args.out,
        settings,
        records,
        drawn,
        canonical_command(args, sizes, trials, None if settings.swept else variants),
        errors,
        planned=len(specs),
    )
    wins = sum(r["success"] for r in records)
    print(
        f"{settings.experiment}: {summary.ran} trials run, {summary.skipped} already done, "
        f"{len(errors)} raised; {wins}/{len(records)} successful in {args.out} "
        f"({summary.wall_s:.0f} s)"
    )
    print(f"wrote {args.out / results.TABLE}, {path}, {len(drawn)} figures in {args.out}/figures")
    for key in errors:
        last = (args.out / runner.ERRORS_DIR / f"{key}.txt").read_text().strip().splitlines()
        print(f"  {key} raised: {last[-1] if last else '?'}", file=sys.stderr)
    return 1 if errors else 0
