"""``tune()``: an Optuna study over the rule thresholds or a C program's constants, from
settings to the best set, its rerun command and the report.

What ``kilotwin tune`` runs (the command only parses, calls this and prints).
"""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from kilotwin.experiments.interrupt import Interrupted
from kilotwin.experiments.tuning.defines import Define
from kilotwin.models import checks

if TYPE_CHECKING:  # (the study module loads only when a study runs)
    from kilotwin.experiments.tuning.study import StudyRun, TuneConfig


@dataclass(frozen=True)
class TuneSettings:
    """What a study searches and how long: the ``kilotwin tune`` options, one field each.

    ``scenario`` a built-in name or a scenario file, at ``size`` (rows, cols); with
    ``program`` (a C file) and ``defines`` the study searches the program's constants,
    else the rule thresholds (``seed_params``: a parameter file tried first). ``study``
    and ``storage`` None: ``SCENARIO-RxC`` (``-multi``) in ``DIR/study.journal``.
    """

    scenario: str = "straight"
    size: tuple[int, int] = (3, 3)
    fidelity: str | None = None  # None: the scenario's
    controller: str | None = None  # None: the scenario's; it must take RuleParams
    program: str | Path | None = None
    defines: tuple[Define, ...] = ()
    trials: int = 40
    seeds_per_trial: int = 2
    storage: str | None = None
    study: str | None = None
    duration_s: float | None = None  # None: the scenario's
    seed_params: str | Path | None = None
    multi_objective: bool = False
    holdout_seeds: int = 5  # fresh seeds comparing best, published and seed set (0: none)
    seed: int = 0

    def problems(self) -> list[str]:
        """Options that do not go together (each named), before anything is built or run."""
        from kilotwin.experiments.program_checks import defines_given_twice

        probs = checks.positive({"trials": self.trials, "seeds_per_trial": self.seeds_per_trial})
        probs += checks.non_negative({"holdout_seeds": self.holdout_seeds})
        probs += checks.seed({"seed": self.seed})
        if self.defines and not self.program:
            probs.append(
                "--define: needs --program FILE.c (the program whose constants are searched)"
            )
        if self.program:
            if not self.defines:
                probs.append("--program: needs at least one --define NAME=LOW:HIGH to search")
            if self.controller:
                probs.append("--program and --controller: give one (the program is the controller)")
            if self.seed_params:
                probs.append("--seed-params: a rule parameter file; it does not go with --program")
            probs += defines_given_twice([d.name for d in self.defines])
        return probs

    def validate(self) -> TuneSettings:
        checks.raise_if(self.problems(), "options")
        return self


@dataclass(frozen=True)
class TuneResult:
    """What a :func:`tune` call did: the study, its best trial and the files written."""

    study_name: str
    out_dir: Path
    summary: StudyRun  # ran, infeasible, errors, before
    best: Any | None  # the best Optuna FrozenTrial (None: no finished trial)
    best_path: Path | None  # best_params.toml
    rerun: str | None  # the `kilotwin run` of the best set
    report: Path

    @property
    def best_loss(self) -> float | None:
        return None if self.best is None else self.best.user_attrs["loss"]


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


def canonical_command(
    s: TuneSettings, study: str, out_dir: Path, workers: int, scheduler: str | None
) -> str:
    """The ``kilotwin tune`` command with every result-changing option spelled out."""
    from kilotwin.experiments.reproduce.workflow import backend_argv

    argv = ["kilotwin", "tune", "--scenario", s.scenario, "--size", "{}x{}".format(*s.size)]
    if s.controller:
        argv += ["--controller", s.controller]
    if s.program:
        argv += ["--program", str(s.program)]
    for d in s.defines:
        argv += ["--define", f"{d.name}={d.low!r}:{d.high!r}" + (":int" if d.integer else "")]
    if s.fidelity:
        argv += ["--fidelity", s.fidelity]
    argv += ["--trials", str(s.trials), "--seeds-per-trial", str(s.seeds_per_trial)]
    if s.duration_s:
        argv += ["--duration", f"{s.duration_s:g}"]
    if s.seed_params:
        argv += ["--seed-params", str(s.seed_params)]
    if s.multi_objective:
        argv.append("--multi-objective")
    argv += ["--seed", str(s.seed), "--holdout-seeds", str(s.holdout_seeds)]
    argv += backend_argv(workers, scheduler)
    if s.storage:
        argv += ["--storage", s.storage]
    return shlex.join([*argv, "--study", study, "--out", str(out_dir)])


def _number(value: float) -> str:
    """A number as short as ``:g`` writes it when that is exact, else with every digit."""
    short = f"{value:g}"
    return short if float(short) == value else repr(float(value))


def rerun_command(s: TuneSettings, best_path: Path, cflags=None) -> str:
    """``kilotwin run`` of the best set on the study's scenario, size and time limit (run's
    seed 0: the tuning seeds are 63-bit, beyond ``--seed``)."""
    argv = ["kilotwin", "run", s.scenario, "--size", "{}x{}".format(*s.size)]
    if s.fidelity:
        argv += ["--fidelity", s.fidelity]
    if s.controller:
        argv += ["--controller", s.controller]
    if s.duration_s:
        argv += ["--duration", _number(s.duration_s)]
    if cflags is None:
        argv += ["--params", str(best_path)]
    else:
        argv += ["--program", str(s.program)]
        for flag in cflags:
            argv += ["--define", flag.removeprefix("-D")]
    return shlex.join(argv)


def study_config(s: TuneSettings):
    """(TuneConfig, seed_sets, compared): the study's scenario and space, the known sets
    enqueued first, and those the best is compared with on the hold-out seeds."""
    from kilotwin.controllers.rule_params import RuleParams
    from kilotwin.experiments.tuning import study as st
    from kilotwin.experiments.tuning.objective import Weights, deform_target_deg, objective_problems

    scenario, label = resolve(s.scenario, s.size, s.duration_s, s.controller, s.fidelity)
    program = None
    if s.program:
        from kilotwin.experiments.tuning import program as prog
        from kilotwin.experiments.tuning.defines import DefinesSpace

        # the program by its file name: its text (sha256 in the fingerprint) is what counts
        scenario = scenario.replace(
            controller="program",
            controller_params={"program": Path(s.program).name},
            params_file=None,
        )
        checks.raise_if(objective_problems(scenario, program=True), "tune")
        space = DefinesSpace(tuple(s.defines))
        program = prog.ProgramSource.read(s.program)
        problems, own = prog.program_problems(program, space)
        checks.raise_if(problems, "tune --program")
        defaults = prog.default_set(space, own)
        seed_sets = (
            {"program-defaults": defaults} if defaults and not space.problems(defaults) else {}
        )
        compared = {"program defaults": defaults} if defaults else {}
    else:
        from kilotwin.experiments.tuning.space import default_space
        from kilotwin.twin.trial import controller_build_problems

        checks.raise_if(objective_problems(scenario), "tune")
        checks.raise_if(controller_build_problems(scenario), "tune")  # a class that raises
        base = RuleParams.from_file(scenario.params_file) if scenario.params_file else RuleParams()
        base = base.replace(**scenario.controller_params)
        space = default_space(base, deform=deform_target_deg(scenario) is not None)
        seed_sets = {"published": RuleParams()}
        if s.seed_params:
            seed_sets["seed-params"] = RuleParams.from_file(s.seed_params)
        compared = {"published": space.decode(space.encode(RuleParams())[0])}
        if s.seed_params:
            compared["analysis-tuned"] = space.decode(space.encode(seed_sets["seed-params"])[0])
    config = st.TuneConfig(
        scenario=scenario,
        label=label,
        space=space,
        trials=s.trials,
        seeds_per_trial=s.seeds_per_trial,
        base_seed=s.seed,
        multi_objective=s.multi_objective,
        weights=Weights(),
        program=program,
    )
    return config, seed_sets, compared


def study_name(s: TuneSettings, label: str) -> str:
    """The study's name: ``s.study``, or ``SCENARIO-RxC`` (``-PROGRAM``, ``-multi`` last)."""
    from kilotwin.experiments.tuning.study import default_study_name

    if s.study:
        return s.study
    default = default_study_name(label, *s.size, s.multi_objective)
    if s.program:  # not the rule's study: straight-3x3-prog (-multi last)
        default = default.removesuffix("-multi") + f"-{Path(s.program).stem}"
        default += "-multi" if s.multi_objective else ""
    return default


def tune(
    settings: TuneSettings,
    out_dir: str | Path | None = None,
    *,
    workers: int = 0,
    scheduler: str | None = None,
    progress: bool = True,
) -> TuneResult:
    """Tune the rule controller's thresholds, or a C program's constants, with Optuna.

    An Optuna study over the rule controller's thresholds (spec 2.3) and, for a scenario
    with a deformation event, alpha and the 2.4 band, each bounded by the analysis (or,
    with ``settings.program``, over the program's ``-D`` constants); every trial runs the
    twin on ``seeds_per_trial`` seeds, as Dask tasks on ``workers`` processes (0: in this
    process) or at ``scheduler``. The study lives in ``out_dir/study.journal`` (default
    ``runs/tune/STUDY``; or ``settings.storage``) and resumes when called again. Writes
    ``best_params.toml`` and ``report.md``.

    Raises ParameterError (nothing run) for bad settings and
    :class:`~kilotwin.experiments.interrupt.Interrupted` on Ctrl-C.
    """
    from kilotwin.experiments.tuning import study as st

    settings.validate()
    if scheduler:  # one that does not answer is refused within the promised time
        from kilotwin.experiments.reproduce.runner import scheduler_problems

        checks.raise_if(scheduler_problems(scheduler), "backend")
    config, seed_sets, compared = study_config(settings)
    name = study_name(settings, config.label)
    out = Path(out_dir) if out_dir is not None else Path("runs") / "tune" / name
    lock, exclusive = st.lock_path(settings.storage, out)
    if not exclusive:  # a storage URL: checked before the folder is made
        storage = st.open_storage(settings.storage, out)
    else:  # a journal file: one that is not Optuna's is named before anything is written
        journal = st.journal_path(settings.storage or None, out)
        checks.raise_if(st.journal_problems(journal), "tune")
    out.mkdir(parents=True, exist_ok=True)
    run = _Run(settings, config, name, out, workers, scheduler, progress)
    with st.study_lock(lock):  # one client per study folder, as reproduce
        if exclusive:  # a journal file: no other client now, so a lock left by a kill goes
            st.clear_stale_journal_lock(settings.storage, out)
            dropped = st.drop_unfinished_journal_line(settings.storage, out)
            if dropped:
                print(
                    f"tune: dropped the journal's unfinished last line ({dropped} bytes, "
                    "left by a killed client); its trial runs again",
                    file=sys.stderr,
                )
            storage = st.open_storage(settings.storage, out)
        return run.locked(storage, seed_sets, compared, exclusive)


@dataclass(frozen=True)
class _Run:
    settings: TuneSettings
    config: TuneConfig
    name: str
    out: Path
    workers: int
    scheduler: str | None
    progress: bool

    def locked(self, storage, seed_sets, compared, exclusive: bool) -> TuneResult:
        """The study run and its report, holding the study's lock; ``compared``: the known
        sets the best is compared with on the hold-out seeds."""
        from kilotwin.experiments.reproduce import runner
        from kilotwin.experiments.tuning import report
        from kilotwin.experiments.tuning import study as st

        s, config, out = self.settings, self.config, self.out
        study = st.open_study(config, storage, self.name, seed_sets, exclusive=exclusive)
        try:
            with runner.open_backend(self.workers, self.scheduler) as backend:
                summary = st.run_study(study, config, backend, progress=self.progress)
                best = st.best_trial(study)
                sets = dict(compared)
                if best is not None:
                    sets["best"] = best.user_attrs["fields"]
                holdout_seeds = config.seeds("holdout", s.holdout_seeds)
                holdout = (
                    st.evaluate_sets(sets, config, holdout_seeds, backend)
                    if holdout_seeds and best is not None
                    else {}
                )
        except KeyboardInterrupt:
            done = sum(st.counted(t) for t in study.get_trials(deepcopy=False))
            raise Interrupted(f"study {self.name!r} holds {done} finished trials") from None
        best_path, rerun = None, None
        if best is not None and config.program is not None:
            cflags = best.user_attrs["cflags"]
            rerun = rerun_command(s, out / report.BEST_FILE, cflags)
            best_path = report.write_best_program(
                str(s.program), cflags, out, rerun, best.number, best.user_attrs["loss"]
            )
        elif best is not None:
            best_path = report.write_best(best.user_attrs["fields"], out)
            rerun = rerun_command(s, best_path)
        report.plot_history(study, out / report.HISTORY_FIGURE)
        path = report.write_report(
            out,
            study,
            config,
            command=canonical_command(s, self.name, out, self.workers, self.scheduler),
            storage=report.storage_label(s.storage, out),
            best=best,
            best_path=best_path,
            rerun=rerun,
            sets=sets,
            holdout=holdout,
            holdout_seeds=holdout_seeds,
        )
        return TuneResult(self.name, out, summary, best, best_path, rerun, path)
