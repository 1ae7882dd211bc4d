"""Runs a plan of trials on Dask (or in-process) and keeps one record per finished trial.

The client writes each trial's record as its future completes and rebuilds the Parquet
table from the records, so an interrupted run loses only the trials in flight and a
rerun of the same command skips every finished trial.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
import traceback
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from kilotwin.controllers.c_source import owned_tempdir, remove_orphaned_tempdirs
from kilotwin.experiments.kill_points import reached
from kilotwin.experiments.locks import exclusive
from kilotwin.experiments.reproduce import results
from kilotwin.experiments.reproduce.trials import Settings, TrialSpec, scenario_for
from kilotwin.models import checks
from kilotwin.twin.progress import Progress

ORPHAN_WAIT_S = 5.0  # at a batch's end: how long a killed batch's worker may take to die
RUN_FILE = "run.json"
LOCK_FILE = ".lock"
ERRORS_DIR = "errors"


@dataclass
class TrialOutput:
    """What a worker sends back: the table record and the trajectory arrays."""

    record: dict
    trajectory: dict
    scenario: dict  # the scenario that ran, as a mapping (its parameter file by its own path)


@contextlib.contextmanager
def _trial_scenario(spec: TrialSpec, settings: Settings) -> Iterator[tuple[Any, str | None]]:
    """(scenario, program file or None) of one trial, its temporary files there while open;
    the parameter file travels as text, not as a path."""
    with contextlib.ExitStack() as stack:
        params_file = None
        if settings.params_text is not None:
            folder = stack.enter_context(owned_tempdir("kilotwin-params-"))
            suffix = Path(settings.params_file or "params.toml").suffix or ".toml"
            params_file = str(Path(folder) / f"params{suffix}")
            Path(params_file).write_text(settings.params_text)
        program_file = None
        if settings.program is not None:  # compiled here, cached by its content
            program_file = stack.enter_context(settings.program.materialised())
        yield scenario_for(spec, settings, params_file, program_file), program_file


def run_trial(spec: TrialSpec, settings: Settings) -> TrialOutput:
    """Run one trial (on a worker)."""
    from kilotwin.twin.run import run

    with _trial_scenario(spec, settings) as (scenario, program_file):
        reached("reproduce.trial-started", spec.key)  # its temporary folders exist now
        result = run(scenario)
        if program_file is not None:  # name the user's program, not its temporary copy
            summary = result.summary
            summary["message"] = summary["message"].replace(
                program_file, str(settings.program.path)
            )
    traj = result.trajectory
    record = results.make_record(spec, settings, scenario, result.summary, traj)
    ran = scenario.replace(params_file=settings.params_file).to_mapping()
    return TrialOutput(record, traj, ran)


def warm_worker(spec: TrialSpec, settings: Settings) -> bool:
    """Once in each worker before its first trial: build ``spec``'s trial without running
    it, so that the twin's and the controller's imports, a C program's or controller's
    build and that model's compilation (cached by its XML, models/lattice.py) are done
    and kept for every later trial. True when it built; a trial that cannot be built
    raises in its own task, where its error is recorded, so here it only returns False."""
    try:
        from kilotwin.twin.trial import Trial

        with _trial_scenario(spec, settings) as (scenario, _):
            Trial(scenario)
    except Exception:
        return False
    return True


class SerialPool:
    """Runs each submitted call in this process, when its result is asked for."""

    def __init__(self) -> None:
        self._queue: deque = deque()

    def submit(self, tag: Any, fn: Callable, *args: Any) -> None:
        self._queue.append((tag, fn, args))

    def __bool__(self) -> bool:
        return bool(self._queue)

    def next_done(self) -> tuple[Any, Any, str | None]:
        """(tag, result or None, traceback text or None) of the next call."""
        tag, fn, args = self._queue.popleft()
        try:
            return tag, fn(*args), None
        except Exception:
            return tag, None, traceback.format_exc()

    def cancel(self) -> None:
        self._queue.clear()


class DaskPool:
    """Submits calls to a ``distributed.Client``; results in completion order."""

    def __init__(self, client: Any) -> None:
        from distributed import as_completed

        self.client = client
        self._tags: dict[Any, Any] = {}
        self._done = as_completed()

    def submit(self, tag: Any, fn: Callable, *args: Any) -> None:
        future = self.client.submit(fn, *args, pure=False, retries=0)
        self._tags[future] = tag
        self._done.add(future)

    def __bool__(self) -> bool:
        return bool(self._tags)

    def next_done(self) -> tuple[Any, Any, str | None]:
        """(tag, result or None, traceback text or None) of the next call to finish."""
        future = next(self._done)
        tag = self._tags.pop(future)
        if future.status == "error":
            exc, tb = future.exception(), future.traceback()
            out, text = None, "".join(traceback.format_exception(type(exc), exc, tb))
        else:
            out, text = future.result(), None
        future.release()
        return tag, out, text

    def cancel(self) -> None:
        if self._tags:
            self.client.cancel(list(self._tags), force=True)
        self._tags.clear()


class Backend(Protocol):
    """Where trials run: ``pool()`` for calls submitted one by one (the tuner's),
    ``run`` for a batch; both yield (tag, output or None, error text or None)."""

    workers: int

    def pool(self) -> SerialPool | DaskPool: ...

    def run(
        self, fn: Callable, specs: Sequence[TrialSpec], settings: Settings
    ) -> Iterator[tuple[TrialSpec, Any, str | None]]: ...


def _run_batch(
    pool: SerialPool | DaskPool, fn: Callable, specs: Sequence[TrialSpec], settings: Settings
) -> Iterator[tuple[TrialSpec, Any, str | None]]:
    """``fn(spec, settings)`` for every spec on ``pool``; what is left is cancelled on close."""
    for spec in specs:  # earlier submissions run first: the plan puts the longest trials first
        pool.submit(spec, fn, spec, settings)
    try:
        while pool:
            yield pool.next_done()
    finally:
        pool.cancel()


class SerialBackend:
    """In this process, one trial after another (debugging, tests, no Dask needed)."""

    workers = 1

    def pool(self) -> SerialPool:
        return SerialPool()

    def run(
        self, fn: Callable, specs: Sequence[TrialSpec], settings: Settings
    ) -> Iterator[tuple[TrialSpec, Any, str | None]]:
        return _run_batch(self.pool(), fn, specs, settings)


class DaskBackend:
    """One Dask task per trial on a ``distributed.Client``; results in completion order."""

    def __init__(self, client: Any):
        self.client = client

    @property
    def workers(self) -> int:
        info = self.client.scheduler_info()
        return max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def pool(self) -> DaskPool:
        return DaskPool(self.client)

    def warm(self, spec: TrialSpec, settings: Settings) -> dict[str, bool]:
        """``warm_worker(spec, settings)`` on every worker at once: by worker address."""
        return self.client.run(warm_worker, spec, settings)

    def run(
        self, fn: Callable, specs: Sequence[TrialSpec], settings: Settings
    ) -> Iterator[tuple[TrialSpec, Any, str | None]]:
        return _run_batch(self.pool(), fn, specs, settings)


SCHEDULER_TIMEOUT_S = 10.0  # how long --scheduler may take to answer before we say so


def scheduler_problems(address: str, timeout_s: float | None = None) -> list[str]:
    """Why ``address`` is not a Dask scheduler that answers within ``timeout_s``
    (SCHEDULER_TIMEOUT_S by default), or []: checked before anything is written. A server
    that accepts the connection and never answers is refused at the deadline too (Dask's
    own Client waits on such a handshake without end)."""
    import asyncio

    timeout_s = SCHEDULER_TIMEOUT_S if timeout_s is None else timeout_s
    where = f"scheduler: {address!r}"
    try:
        from distributed.comm import parse_address

        scheme, location = parse_address(address, strict=False)
    except (ValueError, TypeError) as err:
        return [f"{where} is not a Dask address such as tcp://host:8786 ({err})"]
    if scheme == "tcp":  # a refused or unroutable address is named at once
        import socket

        host, _, port = location.rpartition(":")
        if not port.isdigit() or not 0 < int(port) < 65536 or not host:
            return [f"{where} is not host:port such as tcp://host:8786"]
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
        except OSError as err:
            return [f"{where}: cannot connect ({err.strerror or err})"]

    async def identity() -> None:
        from distributed.comm import connect

        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            reply = await comm.read()
        finally:
            comm.abort()
        kind = reply.get("type") if isinstance(reply, dict) else reply
        if kind != "Scheduler":
            raise ValueError(f"it answered as {kind!r}, not as a Scheduler")

    async def within_deadline() -> None:
        await asyncio.wait_for(identity(), timeout_s)

    try:
        asyncio.run(within_deadline())
    except TimeoutError:
        return [f"{where}: no Dask scheduler answered within {timeout_s:g} s"]
    except Exception as err:  # OSError, CommClosedError, a garbled reply: each named
        return [f"{where}: not a Dask scheduler that answers ({type(err).__name__}: {err})"]
    return []


@contextlib.contextmanager
def open_backend(workers: int, scheduler: str | None = None) -> Iterator[Backend]:
    """``workers`` = 0: in-process; otherwise a LocalCluster of that many processes, or
    the existing cluster at ``scheduler`` (its own workers; ``workers`` is then ignored)."""
    if scheduler is None and workers == 0:
        yield SerialBackend()
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError, TypeError) as err:
            raise checks.ParameterError(
                [
                    f"scheduler: no Dask scheduler answered at {scheduler!r} within "
                    f"{SCHEDULER_TIMEOUT_S:g} s ({type(err).__name__}: {err})"
                ],
                "backend",
            ) from err
        with client:
            yield DaskBackend(client)
        return
    with warnings.catch_warnings():
        # Dask's own notices (a dashboard port already in use, and so on) are not the
        # user's business: the cluster is kilotwin's, its trials report their errors
        warnings.filterwarnings("ignore", category=UserWarning, module=r"distributed(\.|$)")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.WARNING,
        )
    with cluster, Client(cluster) as client:
        yield DaskBackend(client)


@dataclass
class RunSummary:
    """What a reproduce call did: planned, finished before, run now, unsuccessful (now), errors."""

    planned: int
    skipped: int
    ran: int = 0
    unsuccessful: int = 0
    errors: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0


def check_run_file(out_dir: Path, settings: Settings) -> bool:
    """Write ``run.json`` (atomically) on the first run; later runs must have the same
    fingerprint. True when this call wrote it."""
    path = out_dir / RUN_FILE
    current = settings.fingerprint()
    if path.exists():
        stored = results.read_json(path)
        if not isinstance(stored, dict) or not isinstance(stored.get("settings"), dict):
            raise checks.ParameterError(
                [f"{path}: no settings table; remove it or use another --out"], "folder"
            )
        problems = checks.resume_problems(
            stored["settings"],
            current,
            str(out_dir),
            "use another --out, or the same options to resume",
        )
        checks.raise_if(problems, f"resume of {out_dir}")
        return False
    results.atomic_write_text(path, json.dumps({"settings": current}, indent=2) + "\n")
    return True


@contextlib.contextmanager
def _locked(out_dir: Path) -> Iterator[None]:
    """Only one client writes a results folder at a time (released when the process ends)."""
    with exclusive(out_dir / LOCK_FILE, f"another reproduce is writing {out_dir}", "reproduce"):
        yield


def reproduce(
    settings: Settings,
    specs: Sequence[TrialSpec],
    out_dir: Path,
    backend: Backend,
    *,
    progress: bool = True,
    on_record: Callable[[dict], None] | None = None,
    table_every_s: float = 2.0,
    fn: Callable[[TrialSpec, Settings], TrialOutput] = run_trial,
) -> RunSummary:
    """Run every spec not yet recorded in ``out_dir``; keep records and the table current.

    ``on_record`` is called after each new record is on disk (tests use it to interrupt).
    """
    settings.validate()
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    with _locked(out_dir):
        results.remove_stale_temporaries(out_dir)  # a killed writer's; none is live now
        fresh = check_run_file(out_dir, settings)
        records = results.load_records(out_dir)
        keys = [s.key for s in specs]
        if len(set(keys)) != len(keys):
            raise checks.ParameterError(["plan: duplicate trial keys"], "reproduce")
        todo = [s for s in specs if s.key not in records]
        summary = RunSummary(planned=len(specs), skipped=len(specs) - len(todo))
        label = settings.experiment
        if summary.skipped:
            label += f" ({summary.skipped} done before)"
        bar = Progress(len(todo), label, enabled=progress and bool(todo))
        results.write_table(out_dir, records.values())
        last_table = time.monotonic()
        warm = getattr(backend, "warm", None)  # a cluster's workers, with what runs first
        if warm is not None and todo and fn is run_trial:
            warm(todo[0], settings)
        try:
            with contextlib.closing(backend.run(fn, todo, settings)) as stream:
                for spec, output, error in stream:
                    if error is not None:
                        summary.errors[spec.key] = error
                        _save_error(out_dir, spec.key, error)
                        bar.done(raised=True)
                        continue
                    reached("reproduce.trial-returned", spec.key)
                    results.save_trial(out_dir, output.record, output.trajectory, output.scenario)
                    reached("reproduce.trial-saved", spec.key)
                    (out_dir / ERRORS_DIR / f"{spec.key}.txt").unlink(missing_ok=True)
                    records[spec.key] = output.record
                    summary.ran += 1
                    summary.unsuccessful += not output.record["success"]
                    bar.done(success=bool(output.record["success"]))
                    if time.monotonic() - last_table >= table_every_s:
                        results.write_table(out_dir, records.values())
                        last_table = time.monotonic()
                    if on_record is not None:
                        on_record(output.record)
            # a killed batch's workers outlive their client for a moment, so the scan at
            # this batch's first temporary folder may have found them alive: once more,
            # waiting a little for those still running
            remove_orphaned_tempdirs(wait_s=ORPHAN_WAIT_S)
        finally:
            bar.close()
            results.write_table(out_dir, records.values())
            summary.wall_s = time.monotonic() - start
            if fresh and not records and summary.errors and not summary.ran:
                # every trial raised: keep no configuration that nothing ran under, so the
                # same command, its inputs fixed, is not refused as another configuration
                (out_dir / RUN_FILE).unlink(missing_ok=True)
    return summary


def _save_error(out_dir: Path, key: str, text: str) -> None:
    folder = out_dir / ERRORS_DIR
    folder.mkdir(exist_ok=True)
    (folder / f"{key}.txt").write_text(text)


def error_keys(out_dir: Path) -> list[str]:
    """Trials whose last attempt raised (they have no record and run again next time)."""
    folder = out_dir / ERRORS_DIR
    return sorted(p.stem for p in folder.glob("*.txt")) if folder.is_dir() else []


def records_for(out_dir: Path, keys: Iterable[str] | None = None) -> list[dict]:
    """Finished records in ``out_dir`` (all, or those of ``keys``), sorted by key."""
    records = results.load_records(out_dir)
    chosen = records.values() if keys is None else [records[k] for k in keys if k in records]
    return sorted(chosen, key=lambda r: r["key"])
