"""``run(scenario) -> Result``: one trial from its scenario to its written record.

The stepping is ``Trial.advance`` (twin/trial.py); this module runs it to the time
limit, catches a divergence (keeping the healthy samples recorded before it), and
writes the inputs, the trajectory and the summary of spec 3.4 measures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from kilotwin import __version__
from kilotwin.controllers.base import report
from kilotwin.controllers.c_build import ProgramBuildError
from kilotwin.controllers.c_program import ProgramCrashed
from kilotwin.controllers.c_source import ProgramSource
from kilotwin.controllers.geometry import class_geometry
from kilotwin.models import names
from kilotwin.twin.config import to_mapping
from kilotwin.twin.measures import slot_summary, trial_measures
from kilotwin.twin.progress import Progress
from kilotwin.twin.recorder import EVENTS, FINAL, META, PARTIAL
from kilotwin.twin.scenario import RAN_WITH, Scenario
from kilotwin.twin.trial import StopReason, Trial
from kilotwin.twin.world import Divergence


@dataclass
class Result:
    """What a trial produced: status, measures, the trajectory and where it was written."""

    scenario: Scenario
    status: str  # a StopReason value: "success", "timeout", "wall", "diverged", ...
    message: str
    summary: dict
    trajectory: dict[str, np.ndarray]
    out_dir: Path | None = None
    events: list[dict] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.summary.get("success"))


def run(scenario: Scenario, out_dir: Path | None = None, progress: bool = False) -> Result:
    """Run one trial to its end (success, time limit, wall, divergence); ``progress``: a
    bar over simulated seconds on stderr when it is a terminal."""
    wall_start = time.perf_counter()
    trial = Trial(scenario, out_dir)  # every input problem surfaces before a file goes
    recorded = None  # the scenario as its run folder names it (the copies beside it)
    if out_dir is not None:
        inputs = RunInputs.read(scenario)  # before clearing: they may be a rerun's own copies
        clear_run_files(out_dir, keep=trial.recorder.files)
        recorded = _write_inputs(trial, out_dir, inputs)
    title = f"{scenario.name} {scenario.lattice.rows}x{scenario.lattice.cols}"
    # simulated seconds, on a terminal only (a pipe or a log gets the printed summary)
    bar = Progress(round(scenario.duration_s), title, enabled=progress, unit="s", tty_only=True)

    def on_step(k: int, n: int) -> None:
        if k % max(1, n // 200) == 0:
            bar.advance_to(round(scenario.duration_s * k / n))

    status, message = StopReason.TIMEOUT, f"time limit {scenario.duration_s:g} s reached"
    try:
        reason = trial.advance(scenario.duration_s, on_step=on_step if bar.enabled else None)
        if reason is not None:
            status, message = reason, trial.stop_message
    except Divergence as err:
        # The exploded state is the status, never a row: the trajectory ends at the last
        # healthy sample (health is checked before every read), and so do the measures.
        status, message = StopReason.DIVERGED, str(err)
        trial.log(err.t_s, "divergence", module=err.module_id, reason=err.reason)
    except ProgramCrashed as err:  # a module's C program: the trial stops, its data stays
        t = trial.world.time_s  # the co-simulation step whose firmware ticks it ran in
        status, message = StopReason.PROGRAM_CRASHED, f"{err} at t = {t:.3f} s"
        trial.recorder.sample(
            trial.world.time_s,
            trial.world.module_xy_m(),
            trial.world.module_heading_rad(),
            trial.runtime.colors(),
        )
        trial.log(t, "program-crashed", module=err.module_id, signal=err.signal, cause=err.what)
    finally:
        trial.recorder.close()
        if out_dir is not None:
            _write_program_logs(trial, out_dir)
    bar.close()
    traj = trial.recorder.arrays()
    wall_s = time.perf_counter() - wall_start
    summary = _summary(trial, traj, status.value, message, wall_s, recorded)
    result = Result(scenario, status.value, message, summary, traj, out_dir, trial.events)
    if out_dir is not None:  # last and whole: a folder with a summary holds a finished run
        _write_atomic(out_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return result


# Everything a run writes in its folder; a new run removes an earlier run's first, so a
# run killed over an old folder leaves its own files only, never a mix.
SUMMARY = "summary.json"
RUN_FILES = (
    SUMMARY,
    "trajectory.png",
    FINAL,
    PARTIAL,
    META,
    EVENTS,
    "scenario.json",
    "model.xml",
)


def clear_run_files(out_dir: Path, keep: tuple[str, ...] = ()) -> None:
    """Remove an earlier run's files from ``out_dir``, but ``keep`` (the new run's
    recorder has opened them); files a run does not write are left alone. The copies of
    an earlier run's inputs go too, but only those its scenario.json names as copies
    (``program/...``, ``controller/...``, ``params.toml``): a folder of the user's own is
    never emptied."""
    for path in _earlier_copies(out_dir):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.is_file():
            path.unlink()
    for name in RUN_FILES:
        if name not in keep:
            (out_dir / name).unlink(missing_ok=True)
    for name in RUN_FILES:  # a killed run's temporaries (only of the names a run writes)
        for stale in out_dir.glob(f".{name}.*.tmp") if out_dir.is_dir() else []:
            stale.unlink(missing_ok=True)


def _earlier_copies(out_dir: Path) -> list[Path]:
    """The input copies an earlier run's scenario.json in ``out_dir`` names (none when it
    is missing, unreadable or names none)."""
    try:
        data = json.loads((out_dir / "scenario.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(data, dict):
        return []
    named = [data.get("params_file"), str(data.get("controller", "")).rpartition(":")[0]]
    params = data.get("controller_params")
    named.append(params.get("program") if isinstance(params, dict) else None)
    tables = data.get("programs")
    named += (
        [t.get("file") for t in tables if isinstance(t, dict)] if isinstance(tables, list) else []
    )
    out = set()
    for value in named:
        if not isinstance(value, str):
            continue
        head = value.split("/", 1)[0]
        if head in (PROGRAM_FOLDER, CONTROLLER_FOLDER) and (value == head or "/" in value):
            out.add(out_dir / head)  # the run's own folder of copies
        elif value in (f"{PARAMS_STEM}.toml", f"{PARAMS_STEM}.json"):
            out.add(out_dir / value)
    return sorted(out)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def run_folder_problems(out_dir: Path) -> list[str]:
    """Why ``out_dir`` is not one finished run (render reads it): missing or unreadable
    files, or files whose module counts disagree."""
    required = ("model.xml", FINAL, SUMMARY, "scenario.json")  # render draws the scenario too
    missing = [n for n in required if not (out_dir / n).is_file()]
    if missing:
        return [f"{out_dir}: has no {', '.join(missing)} (not a finished run folder?)"]
    problems = []
    try:
        n_summary = json.loads((out_dir / SUMMARY).read_text())["n_modules"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        problems.append(f"{out_dir / SUMMARY}: not a run summary ({type(err).__name__}: {err})")
        n_summary = None
    try:
        with np.load(out_dir / FINAL) as data:
            shapes = {k: data[k].shape for k in ("t_s", "x_m", "y_m", "heading_rad")}
        n_traj = shapes["x_m"][1] if len(shapes["x_m"]) == 2 else None
        if shapes["t_s"][0] == 0 or any(shapes[k] != shapes["x_m"] for k in ("y_m", "heading_rad")):
            problems.append(f"{out_dir / FINAL}: no samples, or arrays of different shapes")
    except Exception as err:  # zipfile, pickle, KeyError: np.load raises many kinds
        problems.append(f"{out_dir / FINAL}: not a trajectory ({type(err).__name__}: {err})")
        n_traj = None
    try:
        model = mujoco.MjModel.from_xml_path(str(out_dir / "model.xml"))
        n_model = sum(
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names.module_body(i)) >= 0
            for i in range(1, model.nbody + 1)
        )
    except Exception as err:  # MuJoCo raises ValueError; be sure to name the file
        problems.append(f"{out_dir / 'model.xml'}: not a model ({str(err).splitlines()[0]})")
        n_model = None
    counts = {"summary": n_summary, "trajectory": n_traj, "model": n_model}
    if not problems and len(set(counts.values())) > 1:
        problems.append(
            f"{out_dir}: files of different runs (modules: "
            + ", ".join(f"{k} {v}" for k, v in counts.items())
            + ")"
        )
    return problems


def _summary(
    trial: Trial,
    traj: dict,
    status: str,
    message: str,
    wall_s: float,
    recorded: dict | None = None,
) -> dict:
    sc = trial.scenario
    recorded = recorded or {}  # a run folder's own names of its input files
    measures = trial_measures(
        traj,
        sc.lattice.rows,
        sc.lattice.cols,
        sc.success,
        stopped_early=status in ("wall", "diverged", "program-crashed"),
        linked=sc.lattice.links != "none",
    )
    sim_s = float(trial.world.time_s)  # physics time, not the last tracker sample (0.5 s apart)
    return {
        "scenario": sc.name,
        "status": status,
        "message": message,
        **measures,
        "n_modules": sc.lattice.rows * sc.lattice.cols,
        "size": f"{sc.lattice.rows}x{sc.lattice.cols}",
        "fidelity": sc.fidelity,
        "controller": recorded.get("controller", sc.controller),
        "controller_params": recorded.get(RAN_WITH, trial.controller_params),
        "seed": sc.seed,
        "simulated_s": sim_s,
        "wall_s": wall_s,
        "real_time_factor": sim_s / wall_s if wall_s > 0 else None,
        "solve_time_s": _solve_time_stats(trial),
        "slots": _slot_stats(trial),
        "channel": dataclasses.asdict(trial.runtime.channel.stats),
        "versions": {
            "kilotwin": __version__,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
        },
    }


def _solve_time_stats(trial: Trial) -> dict | None:
    """Mean and max per-solve time (s) over all modules, for controllers that use a solver."""
    if not trial.controller_info.uses_solver:
        return None
    times = []
    for m in range(trial.runtime.n):
        times += list(report(trial.runtime.controller(m), "solve_times_s"))
    if not times:
        return None
    return {"mean": float(np.mean(times)), "max": float(np.max(times)), "n": len(times)}


def _slot_stats(trial: Trial) -> dict | None:
    """Slots by kind summed over modules and per class (controllers/slots.py), or None
    when the controller does not count them (open-loop, C programs: no Algorithm 2 slots)."""
    sc = trial.scenario
    counts, classes = [], []
    for m in range(trial.runtime.n):
        c = report(trial.runtime.controller(m), "slot_counts")  # a failed module: its inner's
        if c is None:
            return None
        geometry = class_geometry(m + 1, sc.lattice.rows, sc.lattice.cols)  # lattice position
        counts.append(c)
        classes.append("alone" if geometry is None else geometry.cls.name)
    return slot_summary(counts, classes)


# Where a run folder keeps the copies of the files its trial read (scenario.json names
# them relative to itself): the C program with the headers of its folder it includes, a
# user controller's .py file, and the parameter file as params.toml / params.json.
PROGRAM_FOLDER = "program"
CONTROLLER_FOLDER = "controller"
PARAMS_STEM = "params"


def _travelling(given: str | list[str]) -> ProgramSource | str:
    """A program's source to copy into a run folder (several .c files: written as their
    folder), or its absolute path where a header outside its folder keeps it from
    travelling."""
    try:
        return ProgramSource.read(given)
    except ProgramBuildError:  # a header outside its folder: named where it is
        if not isinstance(given, str):
            raise
        return str(Path(given).resolve())


@dataclass(frozen=True)
class RunInputs:
    """The files a trial reads, as text (read before an earlier run's copies are cleared,
    which they may be when a run folder is run again into itself)."""

    program: ProgramSource | str | None = None  # str: an absolute path (does not travel)
    controller: tuple[str, str, str] | None = None  # (file name, its text, the class)
    params: tuple[str, str] | None = None  # (suffix, text) of the parameter file
    programs: tuple[ProgramSource | str, ...] = ()  # each [[programs]] table's program

    @classmethod
    def read(cls, scenario: Scenario) -> RunInputs:
        program = None
        if scenario.controller == "program" and "program" in scenario.controller_params:
            program = _travelling(scenario.controller_params["program"])
        controller = None
        where, colon, attr = scenario.controller.rpartition(":")
        if colon and where.endswith(".py"):
            controller = (Path(where).name, Path(where).read_text(), attr)
        params = None
        if scenario.params_file is not None:
            path = Path(scenario.params_file)
            params = (path.suffix, path.read_text())
        programs = tuple(_travelling(p.file) for p in scenario.programs)
        return cls(program, controller, params, programs)

    def write_to(self, out_dir: Path, mapping: dict) -> dict:
        """The copies written under ``out_dir``; ``mapping`` (a scenario's) naming them
        relative to ``out_dir``."""
        mapping = dict(mapping)
        if self.program is not None:
            if isinstance(self.program, str):
                relative = self.program
            else:
                path = self.program.write_to(out_dir / PROGRAM_FOLDER)
                relative = path.relative_to(out_dir).as_posix()
            mapping["controller_params"] = {**mapping["controller_params"], "program": relative}
            if isinstance(mapping.get(RAN_WITH), dict) and "program" in mapping[RAN_WITH]:
                mapping[RAN_WITH] = {**mapping[RAN_WITH], "program": relative}
        if self.controller is not None:
            name, text, attr = self.controller
            (out_dir / CONTROLLER_FOLDER).mkdir(exist_ok=True)
            (out_dir / CONTROLLER_FOLDER / name).write_text(text)
            mapping["controller"] = f"{CONTROLLER_FOLDER}/{name}:{attr}"
        if self.params is not None:
            suffix, text = self.params
            (out_dir / f"{PARAMS_STEM}{suffix}").write_text(text)
            mapping["params_file"] = f"{PARAMS_STEM}{suffix}"
        if self.programs:  # [[programs]]: each to its own folder, program/programs-K/
            tables = [dict(t) for t in mapping["programs"]]
            for k, source in enumerate(self.programs):
                if not isinstance(source, str):
                    path = source.write_to(out_dir / PROGRAM_FOLDER / f"programs-{k}")
                    tables[k]["file"] = path.relative_to(out_dir).as_posix()
            mapping["programs"] = tables
        return mapping


def _write_inputs(trial: Trial, out_dir: Path, inputs: RunInputs) -> dict:
    """scenario.json (its input files copied beside it and named relative to it) and
    model.xml; the mapping written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mapping = trial.scenario.to_mapping()
    mapping[RAN_WITH] = trial.controller_params  # file over protocol
    if not trial.level.rotors:  # the averaged drive that ran: the folder reruns with it
        mapping["drive"] = to_mapping(trial.drive)
    mapping = inputs.write_to(out_dir, mapping)
    (out_dir / "scenario.json").write_text(json.dumps(mapping, indent=2) + "\n")
    (out_dir / "model.xml").write_text(trial.world.xml)
    return mapping


def _write_program_logs(trial: Trial, out_dir: Path) -> None:
    """``program_log/module_NN.txt``: what each module's C program printed (if it did)."""
    for m in range(trial.runtime.n):
        ctrl = trial.runtime.controller(m)
        log = report(ctrl, "program_log")
        if log:
            folder = out_dir / "program_log"
            folder.mkdir(exist_ok=True)
            (folder / f"module_{trial.uids[m]:02d}.txt").write_text(log)
