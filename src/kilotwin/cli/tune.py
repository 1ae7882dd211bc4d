"""``kilotwin tune``: Optuna over the rule thresholds, or a C program's constants, on Dask."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from kilotwin.cli.arguments import (
    add_command,
    add_controller_option,
    count,
    define_range,
    duration,
    existing_file,
    existing_program,
    interrupted,
    name_text,
    non_empty,
    optional_count,
    output_dir,
    seed,
    size,
)
from kilotwin.cli.reproduce import add_backend_options, backend_argv
from kilotwin.models.fidelity import FIDELITIES


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand and its handler."""
    p = add_command(sub, "tune", handle)
    p.add_argument(
        "--scenario", required=True, metavar="NAME|FILE", help="straight, deform, circle or a file"
    )
    p.add_argument("--size", type=size, default="3x3", metavar="RxC", help="lattice size")
    p.add_argument(
        "--fidelity", choices=sorted(FIDELITIES), help="physics level (default: the scenario's)"
    )
    add_controller_option(p, "the scenario's; it must take RuleParams")
    p.add_argument(
        "--program",
        type=existing_program,
        metavar="FILE.c",
        help="tune a Kilobot C program instead (with the headers of its folder it includes): "
        "its constants given by --define (docs/kilolib.md)",
    )
    p.add_argument(
        "--define",
        dest="defines",
        type=define_range,
        action="append",
        metavar="NAME=LOW:HIGH[:int]",
        help="with --program: search the preprocessor constant NAME in [LOW, HIGH], each trial "
        "built with -DNAME=value (a float; :int for whole numbers); repeatable",
    )
    p.add_argument("--trials", type=count, default=40, metavar="N", help="trials in the study")
    p.add_argument(
        "--seeds-per-trial", type=count, default=2, metavar="N", help="twin runs per trial"
    )
    add_backend_options(p)
    p.add_argument(
        "--storage",
        type=non_empty,
        metavar="FILE|URL",
        help="journal file path or Optuna storage URL (default: DIR/study.journal)",
    )
    p.add_argument(
        "--study",
        type=name_text,
        metavar="NAME",
        help="study name (default: SCENARIO-RxC, -multi appended)",
    )
    p.add_argument(
        "--duration",
        type=duration,
        metavar="SECONDS",
        help="time limit (default: the scenario's)",
    )
    p.add_argument(
        "--out", type=output_dir, metavar="DIR", help="output folder (default: runs/tune/STUDY)"
    )
    p.add_argument(
        "--seed-params", type=existing_file, metavar="FILE", help="a set to enqueue (analysis')"
    )
    p.add_argument(
        "--multi-objective",
        action="store_true",
        help="minimise shortfall, lateral deviation and shape error separately",
    )
    p.add_argument(
        "--holdout-seeds",
        type=optional_count,
        default=5,
        metavar="N",
        help="fresh seeds for best vs published vs seed set in the report (0: skip)",
    )
    p.add_argument("--seed", type=seed, default=0, metavar="N", help="base seed")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def resolve(
    name: str,
    size: tuple[int, int],
    duration_s: float | None,
    controller: str | None = None,
    fidelity: str | None = None,
):
    """(scenario, label) for a built-in name or a scenario file, resized and time-limited,
    with ``controller`` (a name or an import spec) instead of the scenario's, and at the
    ``fidelity`` level, where given."""
    from dataclasses import replace

    from kilotwin.twin.scenario import BUILTIN, builtin, load_scenario

    if name in BUILTIN:
        scenario, label = builtin(name, *size), name
    else:
        path = Path(name)
        if not path.is_file():
            from kilotwin.models import checks

            raise checks.ParameterError(
                [f"scenario: {name!r} is neither a built-in ({', '.join(BUILTIN)}) nor a file"],
                "tune",
            )
        scenario, label = load_scenario(path), path.stem
        scenario = scenario.replace(lattice=replace(scenario.lattice, rows=size[0], cols=size[1]))
    if duration_s is not None:
        scenario = scenario.replace(duration_s=duration_s)
    if controller is not None:
        scenario = scenario.replace(controller=controller)
    if fidelity is not None:
        scenario = scenario.replace(fidelity=fidelity)
    return scenario.validate(), label


def canonical_command(args: argparse.Namespace) -> str:
    """The command with every result-changing option spelled out."""
    argv = ["kilotwin", "tune", "--scenario", args.scenario, "--size", "{}x{}".format(*args.size)]
    if args.controller:
        argv += ["--controller", args.controller]
    if args.program:
        argv += ["--program", str(args.program)]
    for d in args.defines or ():
        argv += ["--define", f"{d.name}={d.low!r}:{d.high!r}" + (":int" if d.integer else "")]
    if args.fidelity:
        argv += ["--fidelity", args.fidelity]
    argv += ["--trials", str(args.trials), "--seeds-per-trial", str(args.seeds_per_trial)]
    if args.duration:
        argv += ["--duration", f"{args.duration:g}"]
    if args.seed_params:
        argv += ["--seed-params", str(args.seed_params)]
    if args.multi_objective:
        argv.append("--multi-objective")
    argv += ["--seed", str(args.seed), "--holdout-seeds", str(args.holdout_seeds)]
    argv += backend_argv(args)
    if args.storage:
        argv += ["--storage", args.storage]
    return shlex.join([*argv, "--study", args.study, "--out", str(args.out)])


def _number(value: float) -> str:
    """A number as short as ``:g`` writes it when that is exact, else with every digit."""
    short = f"{value:g}"
    return short if float(short) == value else repr(float(value))


def rerun_command(args: argparse.Namespace, best_path: Path, cflags=None) -> str:
    """``kilotwin run`` of the best set on the study's scenario, size and time limit (run's
    seed 0: the tuning seeds are 63-bit, beyond ``--seed``)."""
    argv = ["kilotwin", "run", args.scenario, "--size", "{}x{}".format(*args.size)]
    if args.fidelity:
        argv += ["--fidelity", args.fidelity]
    if args.controller:
        argv += ["--controller", args.controller]
    if args.duration:
        argv += ["--duration", _number(args.duration)]
    if cflags is None:
        argv += ["--params", str(best_path)]
    else:
        argv += ["--program", str(args.program)]
        for flag in cflags:
            argv += ["--define", flag.removeprefix("-D")]
    return shlex.join(argv)


def option_problems(args: argparse.Namespace) -> list[str]:
    """Options that do not go together (each named), before anything is built or run."""
    probs = []
    if args.defines and not args.program:
        probs.append("--define: needs --program FILE.c (the program whose constants are searched)")
    if args.program:
        if not args.defines:
            probs.append("--program: needs at least one --define NAME=LOW:HIGH to search")
        if args.controller:
            probs.append("--program and --controller: give one (the program is the controller)")
        if args.seed_params:
            probs.append("--seed-params: a rule parameter file; it does not go with --program")
        from kilotwin.cli.scenario_options import defines_given_twice

        probs += defines_given_twice([d.name for d in args.defines or ()])
    return probs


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
    from kilotwin.controllers.rule_params import RuleParams
    from kilotwin.experiments.tuning import study as st
    from kilotwin.experiments.tuning.objective import Weights, deform_target_deg, objective_problems
    from kilotwin.models import checks

    checks.raise_if(option_problems(args), "options")
    if args.scheduler:  # one that does not answer is refused within the promised time
        from kilotwin.experiments.reproduce.runner import scheduler_problems

        checks.raise_if(scheduler_problems(args.scheduler), "backend")
    scenario, label = resolve(
        args.scenario, args.size, args.duration, args.controller, args.fidelity
    )
    program = None
    if args.program:
        from kilotwin.experiments.tuning import program as prog
        from kilotwin.experiments.tuning.defines import DefinesSpace

        # the program by its file name: its text (sha256 in the fingerprint) is what counts
        scenario = scenario.replace(
            controller="program", controller_params={"program": args.program.name}, params_file=None
        )
        checks.raise_if(objective_problems(scenario, program=True), "tune")
        space = DefinesSpace(tuple(args.defines))
        program = prog.ProgramSource.read(args.program)
        problems, own = prog.program_problems(program, space)
        checks.raise_if(problems, "tune --program")
        defaults = prog.default_set(space, own)
        seed_sets = (
            {"program-defaults": defaults} if defaults and not space.problems(defaults) else {}
        )
        compared = {"program defaults": defaults} if defaults else {}
    else:
        from kilotwin.experiments.tuning.space import default_space

        checks.raise_if(objective_problems(scenario), "tune")
        from kilotwin.twin.trial import controller_build_problems

        checks.raise_if(controller_build_problems(scenario), "tune")  # a class that raises
        base = RuleParams.from_file(scenario.params_file) if scenario.params_file else RuleParams()
        base = base.replace(**scenario.controller_params)
        space = default_space(base, deform=deform_target_deg(scenario) is not None)
        seed_sets = {"published": RuleParams()}
        if args.seed_params:
            seed_sets["seed-params"] = RuleParams.from_file(args.seed_params)
        compared = {"published": space.decode(space.encode(RuleParams())[0])}
        if args.seed_params:
            compared["analysis-tuned"] = space.decode(space.encode(seed_sets["seed-params"])[0])
    config = st.TuneConfig(
        scenario=scenario,
        label=label,
        space=space,
        trials=args.trials,
        seeds_per_trial=args.seeds_per_trial,
        base_seed=args.seed,
        multi_objective=args.multi_objective,
        weights=Weights(),
        program=program,
    )
    rows, cols = args.size
    default = st.default_study_name(label, rows, cols, args.multi_objective)
    if args.program:  # not the rule's study: straight-3x3-prog (-multi last)
        default = default.removesuffix("-multi") + f"-{args.program.stem}"
        default += "-multi" if args.multi_objective else ""
    args.study = args.study or default
    args.out = args.out or Path("runs") / "tune" / args.study
    lock, exclusive = st.lock_path(args.storage, args.out)
    if not exclusive:  # a storage URL: checked before the folder is made
        storage = st.open_storage(args.storage, args.out)
    else:  # a journal file: one that is not Optuna's is named before anything is written
        journal = Path(args.storage) if args.storage else args.out / st.JOURNAL_FILE
        checks.raise_if(st.journal_problems(journal), "tune")
    args.out.mkdir(parents=True, exist_ok=True)
    with st.study_lock(lock):  # one client per study folder, as reproduce
        if exclusive:  # a journal file: no other client now, so a lock left by a kill goes
            st.clear_stale_journal_lock(args.storage, args.out)
            storage = st.open_storage(args.storage, args.out)
        return _tune_locked(args, config, storage, seed_sets, compared, exclusive)


def _tune_locked(args, config, storage, seed_sets, compared, exclusive: bool) -> int:
    """The study run and its report, holding the study's lock; ``compared``: the known
    sets the best is compared with on the hold-out seeds."""
    from kilotwin.experiments.reproduce import runner
    from kilotwin.experiments.tuning import report
    from kilotwin.experiments.tuning import study as st

    study = st.open_study(config, storage, args.study, seed_sets, exclusive=exclusive)
    try:
        with runner.open_backend(args.workers, args.scheduler) as backend:
            summary = st.run_study(study, config, backend, progress=not args.quiet)
            best = st.best_trial(study)
            sets = dict(compared)
            if best is not None:
                sets["best"] = best.user_attrs["fields"]
            holdout_seeds = config.seeds("holdout", args.holdout_seeds)
            holdout = (
                st.evaluate_sets(sets, config, holdout_seeds, backend)
                if holdout_seeds and best is not None
                else {}
            )
    except KeyboardInterrupt:
        done = sum(st.counted(t) for t in study.get_trials(deepcopy=False))
        return interrupted(f"study {args.study!r} holds {done} finished trials")
    best_path, rerun = None, None
    if best is not None and config.program is not None:
        cflags = best.user_attrs["cflags"]
        rerun = rerun_command(args, args.out / report.BEST_FILE, cflags)
        best_path = report.write_best_program(
            str(args.program), cflags, args.out, rerun, best.number, best.user_attrs["loss"]
        )
    elif best is not None:
        best_path = report.write_best(best.user_attrs["fields"], args.out)
        rerun = rerun_command(args, best_path)
    report.plot_history(study, args.out / report.HISTORY_FIGURE)
    path = report.write_report(
        args.out,
        study,
        config,
        command=canonical_command(args),
        storage=report.storage_label(args.storage, args.out),
        best=best,
        best_path=best_path,
        rerun=rerun,
        sets=sets,
        holdout=holdout,
        holdout_seeds=holdout_seeds,
    )
    print(
        f"{args.study}: {summary.ran} trials run, {summary.infeasible} infeasible, "
        f"{summary.errors} raised, {summary.before} done before"
    )
    if best is not None:
        print(f"best: trial {best.number}, loss {best.user_attrs['loss']:.4f}")
        print(f"wrote {best_path}, {path}")
        print(f"rerun: {rerun}")
    return 1 if summary.errors else 0
