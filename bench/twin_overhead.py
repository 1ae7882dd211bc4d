"""The twin's overhead on top of bare MuJoCo stepping, for one trial (one core).

Runs a trial through ``twin.run.run`` (firmware of every module, IR channel,
tracker, ARK, recorder) and compares its wall time with two bare ``mj_step``
loops over the same compiled model and the same simulated time:

- replay: the same motion. A second, untimed run of the trial records what the
  twin wrote into the model before each ``mj_step`` (controls, drag, friction, the
  planar drive's aim);
  the bare loop writes each of those arrays when it changes and steps. Its final state
  must equal the twin's to the bit, so the two did the same physics and the
  difference is the twin's own cost. This is the overhead ratio (target <= 1.5).
- all motors on: every module drives at the calibrated duty throughout (as
  ``bench/step_rate.py``). Cheaper physics than a trial whose modules stop and
  start (friction constraints stick), so this ratio also counts that difference.

``--bounds`` adds what no faster channel or controller could beat: the trial
again with ``IRChannel.step_lists``, the controllers' callbacks, or both answering from
a recording of a first run (same results and effects on the firmware, no work;
the trajectory is checked equal). What is left is physics, the firmware runtime,
tracker and recorder. The replayed controllers have no ``message_rx_batch``: their
receptions are handed over one by one, as for a Python controller. The bounds run the
Python firmware runtime (the compiled one, twin/c/runtime.c, calls neither hook).

Each repeat times the twin and then the bare loop, back to back; the ratio printed
is of the best of each, and the median of the repeats' own ratios is printed beside
it (steadier where the machine's speed drifts between repeats).

    python3 bench/twin_overhead.py [--size 7x7] [--seconds 60] [--controller rule]
                                   [--bounds] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import ctypes
import pstats
import time

import mujoco
import numpy as np

from kilotwin.models.calibration import ModuleSetup
from kilotwin.twin import compiled_window
from kilotwin.twin import trial as trial_module
from kilotwin.twin import world as world_module
from kilotwin.twin.channel import IRChannel
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.run import run
from kilotwin.twin.scenario import Scenario, builtin
from kilotwin.twin.trial import Trial

_CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
_clock = time.perf_counter  # --clock cpu: this process's CPU time (steadier on a shared machine)


def _model_inputs(model: mujoco.MjModel, data: mujoco.MjData) -> list[np.ndarray]:
    """Views of everything the twin writes into the model or data between steps."""
    return [
        data.ctrl,
        model.actuator_gainprm[:, 0],
        model.actuator_biasprm[:, 2],
        model.dof_frictionloss,
        model.geom_friction[:, 0],
        model.wrap_prm,  # the planar drive's aim (models/drive_aim.py), rewritten every step
    ]


def record_inputs(scenario: Scenario) -> tuple[list, np.ndarray]:
    """Run the trial once more, untimed: per mj_step call (nstep, the inputs that changed
    since the last call, as (view index, values) pairs; None: none changed). The steps
    run in Python (the compiled ones call mj_step in C, which no patch sees): the same
    motion to the bit."""
    trial = Trial(scenario, compiled_window=False)
    views = _model_inputs(trial.world.model, trial.world.data)
    records: list[tuple[int, list[tuple[int, np.ndarray]] | None]] = []
    last: list[bytes | None] = [None] * len(views)
    bare_step = mujoco.mj_step

    def recording_step(model, data, nstep=1):
        changed = []
        for i, view in enumerate(views):
            key = view.tobytes()
            if key != last[i]:
                changed.append((i, view.copy()))
                last[i] = key
        records.append((nstep, changed or None))
        bare_step(model, data, nstep=nstep)

    world_module.mujoco.mj_step = recording_step  # patches mujoco itself, until finally
    try:
        trial.advance(scenario.duration_s)
    finally:
        world_module.mujoco.mj_step = bare_step
    return records, trial.world.data.qpos.copy()


def replay(scenario: Scenario, records: list) -> tuple[float, np.ndarray]:
    """Wall time of a bare loop that writes the recorded inputs and steps; final qpos."""
    trial = Trial(scenario)
    model, data = trial.world.model, trial.world.data
    views = _model_inputs(model, data)
    t0 = _clock()
    for nstep, inputs in records:
        if inputs is not None:
            for i, values in inputs:
                views[i][...] = values
        mujoco.mj_step(model, data, nstep=nstep)
    return _clock() - t0, data.qpos.copy()


def interleaved(scenario: Scenario, records: list, segment_s: float) -> tuple[float, float]:
    """Twin and bare loop in alternating segments of ``segment_s`` simulated, each timed:
    (twin stepping, bare same motion), summed. Both see the same machine at nearly the
    same moment, so a drift of its speed (seconds long on a shared machine) cancels."""
    twin, bare = Trial(scenario), Trial(scenario)
    model, data = bare.world.model, bare.world.data
    views = _model_inputs(model, data)
    twin_s = bare_s = 0.0
    k, end = 0, scenario.duration_s
    t = 0.0
    while t < end - 1e-9:
        t = min(t + segment_s, end)
        t0 = _clock()
        twin.advance(t)
        t1 = _clock()
        until = twin.world.data.time - 0.5 * model.opt.timestep
        while k < len(records) and data.time < until:
            nstep, inputs = records[k]
            if inputs is not None:
                for i, values in inputs:
                    views[i][...] = values
            mujoco.mj_step(model, data, nstep=nstep)
            k += 1
        t2 = _clock()
        twin_s, bare_s = twin_s + (t1 - t0), bare_s + (t2 - t1)
    if k != len(records) or not np.array_equal(data.qpos, twin.world.data.qpos):
        raise SystemExit("interleaved: the bare loop did not follow the twin to the bit")
    return twin_s, bare_s


def _no_physics(model: mujoco.MjModel, data: mujoco.MjData, nstep: int = 1) -> None:
    """mj_step without the physics: the time advances, nothing moves."""
    data.time += nstep * model.opt.timestep


def _no_physics_in_c(aim: bool) -> None:
    """The compiled steps (twin/c/window.c) built from now on step with its time-only step,
    and with the planar aim off unless ``aim``: for --no-physics, in this process."""
    base = getattr(compiled_window.CompiledWindow, "_bench_base_init", None)
    base = base or compiled_window.CompiledWindow.__init__

    def init(self, *args, **kwargs):
        base(self, *args, **kwargs)
        self.struct.mj_step = ctypes.cast(self.lib.win_time_only_step, ctypes.c_void_p).value
        self.struct.aim = self.struct.aim and aim

    compiled_window.CompiledWindow._bench_base_init = base
    compiled_window.CompiledWindow.__init__ = init


def all_motors_on(scenario: Scenario, fidelity: str, sim_s: float) -> float:
    """Wall time of a bare mj_step loop with every motor at the calibrated duty."""
    trial = Trial(scenario)
    model, data = trial.world.model, trial.world.data
    duty = ModuleSetup(fidelity).calibrated_duty()
    trial.world.set_duties(np.full((trial.world.n_modules, 2), duty))
    steps = round(sim_s / model.opt.timestep)
    t0 = _clock()
    trial.world.motors.step(data, steps)  # at the planar level, aimed before each step
    return _clock() - t0


_FW_EFFECTS = ("_left", "_right", "_spin_start_s", "_spin_end_s", "_motors_changed", "color")
_CALLBACKS = ("setup", "loop", "message_tx", "message_rx", "ark_rx")
_OPTIONAL = ("next_wake_tick", "listens_to")  # the runtime asks whether a controller has these


class _RecordingController:
    """Wraps a controller; logs each callback's return value and what it did to the firmware."""

    def __init__(self, inner, log: list):
        self.names = [n for n in _CALLBACKS + _OPTIONAL if hasattr(inner, n)]
        for name in self.names:
            setattr(self, name, self._recorder(getattr(inner, name), log))

    @staticmethod
    def _recorder(method, log: list):
        def call(fw, *args):
            before = tuple(getattr(fw, f) for f in _FW_EFFECTS)
            value = method(fw, *args)
            after = tuple(getattr(fw, f) for f in _FW_EFFECTS)
            log.append((value, None if after == before else after))
            return value

        return call


class _ReplayController:
    """Answers every callback from a log of _RecordingController: the controller's work, free."""

    def __init__(self, names: list[str], log: list):
        self._next = iter(log).__next__
        for name in names:  # the same callbacks as the recorded controller, no others
            setattr(self, name, self._replay)

    def _replay(self, fw, *args):
        value, effects = self._next()
        if effects is not None:
            for field, x in zip(_FW_EFFECTS, effects, strict=True):
                setattr(fw, field, x)
        return value


def _python_runtime(*args, **kwargs) -> FirmwareRuntime:
    """The firmware runtime in Python (the bounds patch hooks the compiled one never calls)."""
    return FirmwareRuntime(*args, **{**kwargs, "compiled": False})


class _Free:
    """Patches that make the channel and/or the controllers free (record once, then replay)."""

    def __init__(self, channel: bool, controllers: bool):
        self.channel, self.controllers = channel, controllers
        self.results: list = []
        self.logs: list[list] = []
        self.names: list[list[str]] = []  # each module's recorded callbacks

    def record(self, scenario: Scenario) -> dict:
        real_step, real_make = IRChannel.step_lists, trial_module.make_controllers
        results, logs = self.results, self.logs

        def recording_step(channel, t_end_s, *args):
            results.append(real_step(channel, t_end_s, *args))
            return results[-1]

        def recording_make(sc, n):
            logs[:] = [[] for _ in range(n)]
            made = [_RecordingController(c, g) for c, g in zip(real_make(sc, n), logs, strict=True)]
            self.names = [c.names for c in made]
            return made

        IRChannel.step_lists, trial_module.make_controllers = recording_step, recording_make
        trial_module.FirmwareRuntime = _python_runtime
        try:
            trajectory = run(scenario).trajectory
        finally:
            IRChannel.step_lists, trial_module.make_controllers = real_step, real_make
            trial_module.FirmwareRuntime = FirmwareRuntime
        if not results or not any(logs):  # the runtime calls something else: nothing is free
            raise SystemExit("the recording saw no channel or controller calls: patch the bench")
        return trajectory

    def timed_replay(self, scenario: Scenario) -> tuple[float, dict]:
        real_step, real_make = IRChannel.step_lists, trial_module.make_controllers
        next_result = iter(self.results).__next__

        def replaying_step(channel, t_end_s, *args):
            channel.time_s = t_end_s
            return next_result()

        if self.channel:
            IRChannel.step_lists = replaying_step
        if self.controllers:
            trial_module.make_controllers = lambda sc, n: [
                _ReplayController(names, log)
                for names, log in zip(self.names, self.logs, strict=True)
            ]
        trial_module.FirmwareRuntime = _python_runtime
        try:
            t0 = _clock()
            trajectory = run(scenario).trajectory
            return _clock() - t0, trajectory
        finally:
            IRChannel.step_lists, trial_module.make_controllers = real_step, real_make
            trial_module.FirmwareRuntime = FirmwareRuntime


def mj_step_in_twin_s(scenario: Scenario) -> float:
    """Time spent inside mj_step during one run() (each call timed; nothing else changed)."""
    bare_step, spent = mujoco.mj_step, [0.0]

    def timed_step(model, data, nstep=1):
        t0 = _clock()
        bare_step(model, data, nstep=nstep)
        spent[0] += _clock() - t0

    world_module.mujoco.mj_step = timed_step  # patches mujoco itself, until finally
    try:
        run(scenario)
    finally:
        world_module.mujoco.mj_step = bare_step
    return spent[0]


def free_run_s(scenario: Scenario, repeats: int, channel: bool, controllers: bool) -> float:
    """Best wall time of run() with the channel and/or controllers replayed; trajectory checked."""
    free = _Free(channel, controllers)
    reference = free.record(scenario)
    best = float("inf")
    for _ in range(repeats):
        wall_s, trajectory = free.timed_replay(scenario)
        if any(not np.array_equal(reference[k], trajectory[k]) for k in reference):
            raise SystemExit("the replay changed the trial: the bound is wrong")
        best = min(best, wall_s)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="7x7")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--controller", default="rule")
    parser.add_argument("--fidelity", default="planar")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many timings")
    parser.add_argument("--profile", action="store_true", help="print the top functions")
    parser.add_argument(
        "--no-physics",
        action="store_true",
        help="replace mj_step by a stub that only advances the time: the twin's own work "
        "(modules stand still), timed, or profiled with --profile",
    )
    parser.add_argument(
        "--clock",
        choices=sorted(_CLOCKS),
        default="wall",
        help="wall time (default) or this process's CPU time (steadier when others load "
        "the machine)",
    )
    parser.add_argument(
        "--segment",
        type=float,
        default=5.0,
        help="simulated seconds per segment of the interleaved timing (default 5)",
    )
    parser.add_argument(
        "--bounds", action="store_true", help="also time it with a free channel / controllers"
    )
    args = parser.parse_args()
    global _clock
    _clock = _CLOCKS[args.clock]
    rows, cols = (int(x) for x in args.size.split("x"))
    scenario = builtin("straight", rows, cols).replace(
        controller=args.controller, fidelity=args.fidelity, duration_s=args.seconds
    )
    if args.no_physics:
        world_module.mujoco.mj_step = _no_physics  # patches mujoco itself, for this process
        _no_physics_in_c(aim=True)  # and the compiled steps' own mj_step
    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(run, scenario)
        pstats.Stats(prof).sort_stats(
            "tottime" if not args.no_physics else "cumulative"
        ).print_stats(25)
        return
    if args.no_physics:
        steps = round(scenario.duration_s / scenario.cosim_step_s)
        for aim in (True, False):
            _no_physics_in_c(aim)
            own = []
            for _ in range(args.repeats):
                trial = Trial(scenario)
                t0 = _clock()
                trial.advance(scenario.duration_s)
                own.append(_clock() - t0)
            what = "" if aim else ", planar aim off"
            print(
                f"{args.size} {args.controller}: the twin's own work, no physics{what}: "
                f"{min(own):.3f} s, {1e6 * min(own) / steps:.2f} us a step"
            )
        return
    records, twin_qpos = record_inputs(scenario)
    twin_s, build_s, replay_runs = [], [], []
    for _ in range(args.repeats):  # twin and bare back to back: a drifting machine hits both
        t0 = _clock()
        result = run(scenario)
        twin_s.append(_clock() - t0)
        t0 = _clock()
        Trial(scenario)  # what run() spends before its first step (the bare loops need it too)
        build_s.append(_clock() - t0)
        replay_runs.append(replay(scenario, records))
    sim_s = result.summary["simulated_s"]
    for _, qpos in replay_runs:
        if not np.array_equal(qpos, twin_qpos):
            raise SystemExit("replay did not reproduce the twin's physics: the baseline is wrong")
    replays = [r[0] for r in replay_runs]
    replay_s = min(replays)
    paired = sorted((w - b) / r for w, b, r in zip(twin_s, build_s, replays, strict=True))
    on_s = min(all_motors_on(scenario, args.fidelity, sim_s) for _ in range(args.repeats))
    whole, build = min(twin_s), min(build_s)
    best = whole - build  # the stepping loop; the bare loops also start from a built model
    print(
        f"{args.size} {args.fidelity} {args.controller}, {sim_s:.0f} s simulated, best of "
        f"{args.repeats}, {args.clock} clock"
    )
    print(f"  twin run()        : {whole:7.2f} s, of which build and setup {build:.2f} s")
    print(f"  twin stepping     : {best:7.2f} s, {sim_s / best:7.1f}x real time")
    print(
        f"  bare, same motion : {replay_s:7.2f} s, {sim_s / replay_s:7.1f}x real time "
        "(final state equal to the bit)"
    )
    print(f"  bare, motors on   : {on_s:7.2f} s, {sim_s / on_s:7.1f}x real time")
    ratio = best / replay_s
    print(f"  overhead ratio (twin stepping / bare same motion): {ratio:.2f} (target <= 1.5)")
    median = paired[len(paired) // 2]
    print(f"  the same, median of the {args.repeats} back-to-back pairs   : {median:.2f}")
    pairs = sorted(interleaved(scenario, records, args.segment) for _ in range(args.repeats))
    mixed = sorted(w / b for w, b in pairs)
    print(
        f"  interleaved, {args.segment:g} s segments (twin, bare, twin, ...): ratio "
        f"{mixed[len(mixed) // 2]:.2f} median of {args.repeats} "
        f"({mixed[0]:.2f} to {mixed[-1]:.2f}); twin {pairs[0][0]:.2f} s, bare {pairs[0][1]:.2f} s"
    )
    print(f"  ratio to the motors-on loop                      : {best / on_s:.2f}")
    print(f"  whole run() / bare same motion                   : {whole / replay_s:.2f}")
    if args.bounds:
        cases = {"channel": (True, False), "controllers": (False, True), "both": (True, True)}
        free = {k: free_run_s(scenario, args.repeats, *v) - build for k, v in cases.items()}
        inside = min(mj_step_in_twin_s(scenario) for _ in range(args.repeats))
        print(f"  mj_step inside the twin: {inside:.2f} s (the bare loop: {replay_s:.2f} s)")
        print("  bounds: the same trial with parts replayed from a recording (no work)")
        for name, wall in free.items():
            print(
                f"    free {name:<11s}: {wall:5.2f} s stepping, ratio {wall / replay_s:.2f} "
                f"(that part cost {best - wall:.2f} s)"
            )


if __name__ == "__main__":
    main()
