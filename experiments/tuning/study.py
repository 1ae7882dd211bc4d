"""The Optuna study: storage, seeding with known sets, and the parallel ask-and-tell loop.

Every Optuna trial is K twin trials (one per tuning seed), each one Dask task on the
reproduce runner's cluster (``runner.open_backend``). The client keeps enough Optuna
trials in flight to fill the workers, tells each one as its last seed returns, and
is the only process that touches the storage: workers need neither Optuna nor a
shared file system. The default storage is Optuna's journal file ``DIR/study.journal``;
``--storage`` takes another journal path or any Optuna storage URL (a server database
for many machines on one study: each machine runs its own client and cluster).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from kilotwin.controllers.c_source import ProgramSource
from kilotwin.experiments.kill_points import reached
from kilotwin.experiments.locks import exclusive
from kilotwin.experiments.reproduce.trials import trial_seed
from kilotwin.experiments.tuning.defines import DefinesSpace
from kilotwin.experiments.tuning.objective import OBJECTIVES, Weights, aggregate, evaluate
from kilotwin.experiments.tuning.space import SearchSpace
from kilotwin.models import checks
from kilotwin.twin.scenario import Scenario

JOURNAL_FILE = "study.journal"
# Trial user attributes written by this module.
ORIGIN, CLIENT, INFEASIBLE, ERROR = "origin", "client", "infeasible", "error"


@dataclass(frozen=True)
class TuneConfig:
    """What a study is: scenario, space, seeds, objective (its fingerprint), and how many.

    The space is the rule thresholds (:class:`SearchSpace`), or with ``program`` a C
    program's constants (:class:`DefinesSpace`, the scenario's controller ``program``).
    """

    scenario: Scenario  # validated, time limit applied
    label: str  # scenario name or file stem, used in seeds and the default study name
    space: SearchSpace | DefinesSpace
    trials: int  # total finished trials the study should hold
    seeds_per_trial: int = 1
    base_seed: int = 0
    multi_objective: bool = False
    weights: Weights = field(default_factory=Weights)
    program: ProgramSource | None = None

    @property
    def size(self) -> str:
        return f"{self.scenario.lattice.rows}x{self.scenario.lattice.cols}"

    def seeds(self, purpose: str = "tune", count: int | None = None) -> list[int]:
        """Seeds by key (``purpose-label``, size, index), as reproduce derives trial seeds."""
        lat = self.scenario.lattice
        n = self.seeds_per_trial if count is None else count
        experiment = f"{purpose}-{self.label}"
        return [trial_seed(self.base_seed, experiment, lat.rows, lat.cols, k) for k in range(n)]

    def fingerprint(self) -> dict[str, Any]:
        """The settings that change trial values (a study holds one fingerprint)."""
        scenario_text = json.dumps(self.scenario.replace(seed=0).to_mapping(), sort_keys=True)
        program = (  # only with a program: rule studies keep their fingerprint
            {"program_sha256": self.program.sha256} if self.program is not None else {}
        )
        return {
            "scenario_sha256": hashlib.sha256(scenario_text.encode()).hexdigest()[:16],
            "size": self.size,
            "duration_s": self.scenario.duration_s,
            "seeds": self.seeds(),
            "multi_objective": self.multi_objective,
            "weights": asdict(self.weights),
            "space": self.space.fingerprint(),
            "fixed": self.space.fixed(),
            **program,
        }


def default_study_name(label: str, rows: int, cols: int, multi_objective: bool) -> str:
    """``straight-3x3`` (``-multi`` for the multi-objective study)."""
    return f"{label}-{rows}x{cols}" + ("-multi" if multi_objective else "")


def open_storage(spec: str | None, out_dir: Path) -> Any:
    """None: the journal file DIR/study.journal; a URL (``x://``): as given; else a journal."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if spec is not None and "://" in spec:
        import optuna

        try:  # connect now, so that a bad URL is named before anything runs
            return optuna.storages.get_storage(spec)
        except Exception as err:  # SQLAlchemy, Redis, gRPC: each raises its own kind
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            raise checks.ParameterError(
                [f"storage: cannot open {spec!r} ({type(err).__name__}: {first})"], "tune"
            ) from err
    path = journal_path(spec, out_dir)
    checks.raise_if(journal_problems(path), "tune")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    except OSError as err:
        raise checks.ParameterError(
            [f"storage: cannot open the journal {str(path)!r} ({err.strerror or err})"], "tune"
        ) from err


def journal_problems(path: Path) -> list[str]:
    """Why the file at ``path`` is not an Optuna journal (named as FILE:LINE), or [] (also
    for a file not there yet): every line that ends in a newline is one JSON object with
    an ``op_code`` (Optuna raises on a bad one once another follows, and the client
    appends one at once); what follows the last newline is not read (Optuna's rule for a
    line a killed client left unfinished)."""
    import json

    if not path.exists():
        return []
    if path.is_dir():
        return [f"storage: {path} is a folder, not a journal file"]
    try:
        lines = path.read_bytes().split(b"\n")
    except OSError as err:
        return [f"storage: {path}: {err.strerror or err}"]
    complete = lines[:-1]  # what follows the last newline is not read
    for number, line in enumerate(complete, start=1):
        try:
            entry = json.loads(line)
        except ValueError as err:  # JSON or UTF-8
            return [f"storage: {path}:{number}: not a line of an Optuna journal ({err})"]
        if not isinstance(entry, dict) or not isinstance(entry.get("op_code"), int):
            return [f"storage: {path}:{number}: not a line of an Optuna journal (no op_code)"]
    return []


def lock_path(spec: str | None, out_dir: Path) -> tuple[Path, bool]:
    """(the lock file of a study, whether holding it excludes every other client): beside
    its journal file, or in the output folder for a storage URL (other folders may share
    a server database, so that lock is not exclusive)."""
    if spec is not None and "://" in spec:
        return out_dir / ".tune-lock", False
    journal = journal_path(spec, out_dir)
    return journal.with_name(journal.name + ".client-lock"), True  # not Optuna's .lock


def journal_path(spec: str | None, out_dir: Path) -> Path:
    """The journal file of a storage given as a path (``spec``), or the output folder's."""
    return Path(spec) if spec is not None else out_dir / JOURNAL_FILE


def clear_stale_journal_lock(spec: str | None, out_dir: Path) -> bool:
    """Remove the lock Optuna's journal left when its client was killed holding it (Optuna
    waits 30 s before breaking it). Only call this holding :func:`study_lock` on that
    journal: no live kilotwin client can hold Optuna's lock then."""
    journal = journal_path(spec, out_dir)
    stale = journal.with_name(journal.name + ".lock")
    if stale.is_symlink() or stale.exists():
        stale.unlink(missing_ok=True)
        return True
    return False


def drop_unfinished_journal_line(spec: str | None, out_dir: Path) -> int:
    """Cut what follows the journal's last newline: a line a killed client left unfinished.

    Optuna never reads that tail, but its next append would join it into one bad line and
    the journal would no longer load. Only call this holding :func:`study_lock` on that
    journal (no live client can be writing then). Returns the bytes dropped (0: none).
    """
    journal = journal_path(spec, out_dir)
    if not journal.is_file():
        return 0
    with journal.open("rb+") as fh:
        data = fh.read()  # journal_problems has read it whole already
        size, keep = len(data), data.rfind(b"\n") + 1  # 0 where it holds no newline
        if keep < size:
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
    return size - keep


def _client_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def open_study(
    config: TuneConfig,
    storage: Any,
    name: str,
    seed_sets: dict[str, Any],
    exclusive: bool = False,
):
    """Create or load the study, check its fingerprint, recover stale trials, enqueue seeds.

    ``seed_sets``: origin -> a set to enqueue (a RuleParams, or a program's constants by
    name); ``exclusive``: this process holds the study's lock (:func:`study_lock`)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    directions = ["minimize"] * (len(OBJECTIVES) if config.multi_objective else 1)
    study = optuna.create_study(
        storage=storage, study_name=name, directions=directions, load_if_exists=True
    )
    current = json.loads(json.dumps(config.fingerprint()))
    stored = study.user_attrs.get("fingerprint")
    if stored is None:
        study.set_user_attr("fingerprint", current)
    else:
        problems = checks.resume_problems(
            stored, current, f"study {name!r}", "use another --study, or the same options to resume"
        )
        checks.raise_if(problems, f"resume of study {name!r}")
    _recover_stale(study, list(config.space.names), exclusive)
    for origin, params in seed_sets.items():
        values, clipped = config.space.encode(params)
        attrs = {ORIGIN: origin} | ({"clipped": clipped} if clipped else {})
        study.enqueue_trial(values, user_attrs=attrs, skip_if_exists=True)
    return study


@contextlib.contextmanager
def study_lock(path: Path) -> Iterator[None]:
    """Only one tune client works on a study folder (or journal) at a time: the lock is
    held for the whole run and released by the kernel when the process ends, even by
    kill -9. While it is held, an unfinished trial of this study is a dead client's."""
    busy = f"another tune is working on this study ({path} is locked)"
    with exclusive(path, busy, "tune"):
        yield


def _recover_stale(study: Any, names: list[str], exclusive: bool = False) -> None:
    """Fail the RUNNING trials of dead clients and enqueue their parameter sets again.

    A dead client is one on this host whose pid is gone; with ``exclusive`` (the study's
    journal is locked by this process), also a trial with no owner yet: its client died
    between claiming it and tagging it. A set is requeued only when it was whole (every
    name in ``names``) or enqueued: a client killed while the sampler wrote its values one
    by one had no set yet, so none is lost, and a part of one is not a set to evaluate.
    """
    from optuna.trial import TrialState

    host = socket.gethostname()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = t.user_attrs.get(CLIENT, "")
        owner_host, _, pid = owner.rpartition(":")
        dead = owner_host == host and pid.isdigit() and not _pid_alive(int(pid))
        if dead or (exclusive and not owner):
            fixed = t.system_attrs.get("fixed_params")
            whole = dict(t.params) if set(names) <= set(t.params) else None
            _interrupt(study, t.number, fixed or whole, t.user_attrs.get(ORIGIN))


def _interrupt(study: Any, number: int, params: dict | None, origin: str | None) -> None:
    """Enqueue an unfinished trial's params again (once; None: nothing to requeue), then
    fail it (not counted: no error attribute). In this order a kill between the two loses
    nothing, and the next recovery does not enqueue it twice."""
    from optuna.trial import TrialState

    requeued = any(
        t.user_attrs.get("requeued_from") == number for t in study.get_trials(deepcopy=False)
    )
    if params and not requeued:
        study.enqueue_trial(
            params, user_attrs={ORIGIN: origin or "requeued", "requeued_from": number}
        )
    study.tell(number, state=TrialState.FAIL, skip_if_finished=True)


def counted(trial: Any) -> bool:
    """Trials that use up the budget: complete, infeasible, or raised (not interrupted)."""
    from optuna.trial import TrialState

    if trial.state in (TrialState.COMPLETE, TrialState.PRUNED):
        return True
    return trial.state == TrialState.FAIL and ERROR in trial.user_attrs


def workers_of(backend: Any) -> int:
    return max(1, int(getattr(backend, "workers", 1)))


@dataclass
class StudyRun:
    """What one tune call did."""

    name: str
    ran: int = 0
    infeasible: int = 0
    errors: int = 0
    before: int = 0
    trial_wall_s: list[float] = field(default_factory=list)


@dataclass
class _Pending:
    trial: Any
    fields: dict
    metrics: list = field(default_factory=list)
    error: str | None = None
    failed: int = 0


def run_study(
    study: Any,
    config: TuneConfig,
    backend: Any,
    *,
    on_tell: Callable[[Any], None] | None = None,
    progress: bool = True,
) -> StudyRun:
    """Run trials until the study holds ``config.trials`` counted ones (resumes a study).

    Counted: complete, infeasible (pruned before any simulation) or raised; a trial
    interrupted in flight is failed without counting and enqueued again.

    ``on_tell`` is called with each told trial number (tests use it to interrupt).
    """
    import optuna
    from optuna.trial import TrialState

    from kilotwin.twin.progress import Progress

    before = sum(counted(t) for t in study.get_trials(deepcopy=False))
    summary = StudyRun(study.study_name, before=before)
    todo = max(0, config.trials - before)

    def reseed(drawn: int) -> None:
        """The sampler for the ``drawn``-th set: seeded by that index, so that a study
        killed and resumed draws the sets of one never interrupted (same history, same
        seed; a set lost in flight is enqueued again, not drawn anew)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.sampler = optuna.samplers.TPESampler(
                seed=config.base_seed + drawn, constant_liar=True, multivariate=True
            )

    pool = backend.pool()
    per_round = max(1, -(-workers_of(backend) // config.seeds_per_trial))
    seeds = config.seeds()
    label = study.study_name + (f" ({before} done before)" if before else "")
    bar = Progress(todo, label, enabled=progress and todo > 0)
    pending: dict[int, _Pending] = {}

    def wanted() -> bool:
        done = sum(counted(t) for t in study.get_trials(deepcopy=False))
        return done + len(pending) < config.trials

    def ask() -> None:
        reseed(sum(counted(t) for t in study.get_trials(deepcopy=False)) + len(pending))
        trial = study.ask()
        reached("tune.asked", str(trial.number))  # RUNNING, not yet tagged with its client
        trial.set_user_attr(CLIENT, _client_id())
        fields = config.space.decode(config.space.suggest(trial))
        reached("tune.suggested", str(trial.number))  # claimed, its set whole
        problems = config.space.problems(fields)
        if problems:
            trial.set_user_attr(INFEASIBLE, problems)
            study.tell(trial, state=TrialState.PRUNED)
            summary.infeasible += 1
            bar.done(success=False)  # infeasible: told, not run
            _told(trial.number)
            return
        pending[trial.number] = _Pending(trial, fields)
        for seed in seeds:
            pool.submit(trial.number, evaluate, config.scenario, fields, seed, config.program)

    def _told(number: int) -> None:
        if on_tell is not None:
            on_tell(number)

    try:
        while True:
            while len(pending) < per_round and wanted():
                ask()
            if not pending:
                break
            number, out, error = pool.next_done()
            reached("tune.seed-returned", str(number))
            job = pending[number]
            if error is not None:
                job.error, job.failed = job.error or error, job.failed + 1
            else:
                job.metrics.append(out)
                summary.trial_wall_s.append(out["wall_s"])
            if len(job.metrics) + job.failed < len(seeds):
                continue
            del pending[number]
            reached("tune.before-tell", str(number))
            _finish(study, job, config)
            reached("tune.told", str(number))
            if job.error is not None:
                summary.errors += 1
            else:
                summary.ran += 1
            bar.done(raised=job.error is not None)
            _told(number)
    except BaseException:
        bar.close()
        pool.cancel()
        for job in pending.values():
            _interrupt(study, job.trial.number, job.trial.params, job.trial.user_attrs.get(ORIGIN))
        raise
    bar.close()
    return summary


def _finish(study: Any, job: _Pending, config: TuneConfig) -> None:
    """Tell one trial: its values (means over seeds) and the per-seed metrics as attributes."""
    from optuna.trial import TrialState

    trial = job.trial
    if job.error is not None:
        trial.set_user_attr(ERROR, job.error[-4000:])
        study.tell(trial, state=TrialState.FAIL)
        return
    agg = aggregate(job.metrics, config.weights)
    for key, value in agg.items():
        trial.set_user_attr(key, value)
    trial.set_user_attr("per_seed", job.metrics)
    trial.set_user_attr("fields", job.fields)
    if config.program is not None:  # what the program was built with: -DNAME=value
        trial.set_user_attr("cflags", config.space.cflags(job.fields))
    values = [agg[k] for k in OBJECTIVES] if config.multi_objective else agg["loss"]
    study.tell(trial, values)


def best_trial(study: Any) -> Any | None:
    """The best complete trial: the lowest loss (multi-objective: on the Pareto front)."""
    from optuna.trial import TrialState

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        return None
    front = study.best_trials if len(study.directions) > 1 else complete
    return min(front, key=lambda t: (t.user_attrs["loss"], t.number))


def evaluate_sets(
    sets: dict[str, dict], config: TuneConfig, seeds: list[int], backend: Any
) -> dict[str, dict[str, Any]]:
    """Each named field set on the given seeds, in parallel: aggregates and per-seed metrics."""
    pool = backend.pool()
    unique: dict[str, str] = {}  # a repeated field set (best = published) runs once
    for name, fields in sets.items():
        key = json.dumps(fields, sort_keys=True)
        if key in unique.values():
            continue
        unique[name] = key
        for seed in seeds:
            pool.submit(name, evaluate, config.scenario, fields, seed, config.program)
    per: dict[str, list] = {name: [] for name in unique}
    errors: dict[str, str] = {}
    while pool:
        name, out, error = pool.next_done()
        if error is not None:
            errors[name] = error
        else:
            per[name].append(out)
    for name, fields in sets.items():
        if name not in unique:
            first = next(n for n, k in unique.items() if k == json.dumps(fields, sort_keys=True))
            per[name] = per[first]
            if first in errors:
                errors[name] = errors[first]
    result = {}
    for name, metrics in per.items():
        if name in errors or not metrics:
            result[name] = {"error": errors.get(name, "no trials")}
        else:
            result[name] = {**aggregate(metrics, config.weights), "per_seed": metrics}
    return result
