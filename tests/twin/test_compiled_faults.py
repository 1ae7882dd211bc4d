"""Module faults (controllers/faults.py FailedModule) on the compiled firmware runtime
(twin/c/runtime.c): equal to the Python runtime to the bit, in trials, in the state
get_state copies and across a restore; and the fault's rules where they are subtle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from kilotwin.controllers.faults import FailedModule
from kilotwin.controllers.rule_c import RuleCController
from kilotwin.twin import compiled_runtime
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import MotorCalibration
from kilotwin.twin.scenario import FaultConfig, builtin
from kilotwin.twin.trial import Trial

from .test_compiled_runtime import _assert_same, _outcome

pytestmark = pytest.mark.skipif(
    compiled_runtime._library() is None, reason="no C compiler for twin/c/runtime.c"
)

MOTORS, IR, BOTH = (True, False), (False, True), (True, True)  # (motors_off, ir_off)


def _faulty(protocol: str, seed: int, seconds: float, *faults: FaultConfig):
    return builtin(protocol, 3, 3).replace(
        controller="rule-c", seed=seed, duration_s=seconds, faults=faults
    )


def _fault(module: int, kind: tuple[bool, bool], after_s: float) -> FaultConfig:
    return FaultConfig(module=module, motors_off=kind[0], ir_off=kind[1], after_s=after_s)


def _state(trial: Trial) -> dict:
    """Everything get_state copies that the two runtimes must agree on (not addresses)."""
    saved = trial.runtime.get_state()
    firmware = []
    for fw in saved["firmware"]:
        fields = {k: v for k, v in vars(fw).items() if k != "rng"}
        firmware.append({**fields, "rng": fw.rng.bit_generator.state})
    controllers = []
    for ctrl in saved["controllers"]:
        fields = {}
        if isinstance(ctrl, FailedModule):
            fields = {"stopped": ctrl.stopped, "dead_view": ctrl._dead is not None}
            ctrl = ctrl.inner
        own = ctrl.__getstate__()
        controllers.append({**fields, "state": own["_state"], "wake": own["_wake"]})
    return {
        "runtime": dataclasses.asdict(saved["runtime"]),
        "firmware": firmware,
        "controllers": controllers,
        "channel": dataclasses.asdict(saved["channel"].stats),
    }


def _fault_tick(after_s: float, trial: Trial) -> int:
    return math.ceil(after_s / trial.runtime.params.tick_period_s)


@pytest.mark.parametrize(
    "kind, after_s, seed",
    [
        (MOTORS, 0.0, 21),
        (MOTORS, 6.0, 21),  # a delivery ends the window before its fault tick
        (MOTORS, 2.0, 21),
        (IR, 0.0, 4),
        (IR, 4.0, 4),
        (BOTH, 0.0, 5),
        (BOTH, 3.0, 5),
    ],
)
def test_a_fault_runs_compiled_equal_to_the_python_runtime(kind, after_s, seed):
    m = 4 if kind[0] else 1  # the centre module (motors), P2 (IR)
    scenario = _faulty("straight", seed, 12.0, _fault(m + 1, kind, after_s))
    trials = {}
    for compiled in (True, False):
        trial = trials[compiled] = Trial(scenario, compiled_runtime=compiled)
        trial.advance(0.05)  # the first window: every module has started
        assert trial.runtime.compiled == compiled
        duties = []
        for k in range(1, 49):  # every 0.25 s: the failed module's duties
            trial.advance(0.25 * k)
            duties.append((0.25 * k, tuple(trial.runtime.duties(trial.world.time_s)[m])))
        assert trial.runtime.compiled == compiled  # reading duties leaves it compiled
        if kind[0]:  # dead motors from the fault tick on (at most two ticks on), not before
            assert all(d == (0, 0) for t, d in duties if t >= after_s + 0.07)
            assert after_s == 0.0 or any(d != (0, 0) for t, d in duties if t < after_s)
    _assert_same(_outcome(trials[True]), _outcome(trials[False]))
    assert _state(trials[True]) == _state(trials[False])
    compiled = trials[True]
    start = _fault_tick(after_s, compiled)
    state = compiled.runtime.get_state()["runtime"]
    ticks = int(compiled.runtime.kilo_ticks()[m])
    if kind[1]:  # silent from the fault on: its last offer was due before then
        assert state.tx_offer[m] is None
        assert state.tx_due[m] <= start + 2 * compiled.runtime.params.tx_period_ticks < ticks
    assert compiled.runtime.controller(m).stopped == kind[0]
    assert compiled.runtime.channel.stats.delivered > 0


@pytest.mark.parametrize("controller", ["rule-c", "rule-leaderless-c"])
def test_faults_with_the_arks_of_the_circle_as_in_python(controller):
    # the ARK's bits every sample (to P1; to every module leaderless): what waits with
    # them in a deaf module's inbox is dropped at its tick
    faults = (
        _fault(1, BOTH, 5.0),
        _fault(8, IR, 9.0),
        _fault(6, BOTH, 0.0),
        _fault(3, MOTORS, 4.0),
    )
    scenario = _faulty("circle", 2, 20.0, *faults).replace(controller=controller)
    trials = [Trial(scenario, compiled_runtime=c) for c in (True, False)]
    for t_s in np.arange(1.0, scenario.duration_s + 0.5, 1.0):  # the states all along
        for trial in trials:
            trial.advance(t_s)
        assert _state(trials[0]) == _state(trials[1])
    assert trials[0].runtime.compiled and not trials[1].runtime.compiled
    _assert_same(*map(_outcome, trials))


def _assert_continued_alike(trial: Trial, reference: Trial) -> None:
    """A restored trial reaches the reference's outcome (its recorder is not rewound)."""
    out, ref = _outcome(trial), _outcome(reference)
    for key in ("qpos", "ticks", "duties"):
        assert np.array_equal(out[key], ref[key]), key
    for key in ("channel", "slots"):
        assert out[key] == ref[key], key


def test_state_across_the_fault_is_the_python_runtimes_and_restores():
    scenario = _faulty("straight", 21, 10.0, _fault(5, MOTORS, 6.0))
    compiled, python = (Trial(scenario, compiled_runtime=c) for c in (True, False))
    start = _fault_tick(6.0, compiled)
    fault_s = compiled.runtime.tick_phase_s[4] + start * compiled.runtime.tick_period_s[4]
    assert 6.0 <= fault_s < 6.07
    for t_s in (5.9, fault_s - 0.01, fault_s + 0.01, 9.0):  # before the stop, ... after it
        compiled.advance(t_s)
        python.advance(t_s)
        state = _state(compiled)
        assert state == _state(python)
        assert compiled.runtime.compiled  # get_state leaves it compiled
        stopped, own_wake = (state["controllers"][4][k] for k in ("stopped", "wake"))
        assert stopped == (compiled.runtime.time_s >= fault_s)
        # the runtime's wake has the fault's start until the stop; set_wake got the own one
        assert state["runtime"]["wake"][4] == (own_wake if stopped else min(own_wake, start))
    straight_through = Trial(scenario, compiled_runtime=True)
    straight_through.advance(scenario.duration_s)
    again = Trial(scenario, compiled_runtime=True)
    again.advance(5.9)
    saved = again.get_state()  # before the fault: the stop is still to come
    assert not saved["runtime"]["controllers"][4].stopped
    again.advance(scenario.duration_s)
    reference = Trial(scenario, compiled_runtime=False)
    reference.advance(5.9)
    for restored_into in (again, reference):
        restored_into.set_state(saved)
        restored_into.advance(scenario.duration_s)
        assert restored_into.runtime.compiled == (restored_into is again)
        _assert_continued_alike(restored_into, straight_through)
        assert _state(restored_into) == _state(straight_through)
    assert again.runtime.controller(4).stopped


def test_leaving_the_compiled_runtime_keeps_the_stop():
    scenario = _faulty("straight", 3, 8.0, _fault(2, MOTORS, 2.0))
    results = []
    for compiled in (True, False):
        trial = Trial(scenario, compiled_runtime=compiled)
        trial.advance(3.0)
        assert trial.runtime.firmware(1).kilo_ticks > _fault_tick(2.0, trial)  # hands back
        assert not trial.runtime.compiled
        assert trial.runtime.controller(1).stopped  # the stop made in C, stored
        trial.advance(scenario.duration_s)
        assert trial.runtime.compiled == compiled
        results.append(_outcome(trial))
    _assert_same(*results)


def _runtime(compiled: bool, after_s: float) -> FirmwareRuntime:
    cal = MotorCalibration(70, 70, 70, 70)
    controllers = [RuleCController() for _ in range(4)]
    controllers[1] = FailedModule(controllers[1], motors_off=True, after_s=after_s)
    return FirmwareRuntime(
        controllers, [cal] * 4, rows=2, cols=2, seed=3, compiled=None if compiled else False
    )


def test_an_ark_at_the_fault_tick_stops_the_motors_as_in_python():
    """FailedModule.ark_rx makes the stop when an ARK waits at the fault tick: the wake is
    asked again after it (the controller's own), as the Python runtime does."""
    positions = np.array([[0.0, 0.0], [0.031, 0.0], [0.0, 0.031], [0.031, 0.031]])
    after_s = 2.0
    runs = []
    for compiled in (True, False):
        runtime = _runtime(compiled, after_s)
        start = math.ceil(after_s / runtime.params.tick_period_s)
        tick_s = runtime.tick_phase_s[1] + start * runtime.tick_period_s[1]
        runtime.advance(tick_s - 1e-4, positions)  # just before the fault tick
        assert runtime.compiled == compiled
        assert runtime.kilo_ticks()[1] == start
        runtime.send_ark(1, {"target": "left"})
        runtime.advance(tick_s + 1e-4, positions)
        assert runtime.controller(1).stopped
        assert tuple(runtime.duties(tick_s + 1e-4)[1]) == (0, 0)
        runtime.advance(6.0, positions)
        runs.append(runtime)
    for m in range(4):
        assert runs[0].controller(m).slot_counts == runs[1].controller(m).slot_counts
    assert np.array_equal(runs[0].duties(6.0), runs[1].duties(6.0))
    assert np.array_equal(runs[0].kilo_ticks(), runs[1].kilo_ticks())
    first, second = (dataclasses.asdict(r.get_state()["runtime"]) for r in runs)
    for state in (first, second):  # no physics read the duties: each change once will do
        state["duty_dirty"] = list(dict.fromkeys(state["duty_dirty"]))
    assert first == second
    first, second = (r.get_state() for r in runs)
    for a, b in zip(first["controllers"], second["controllers"], strict=True):
        a, b = compiled_runtime.compiled_parts(a)[0], compiled_runtime.compiled_parts(b)[0]
        assert (a._state.raw, a._wake) == (b._state.raw, b._wake)


def test_a_fault_later_than_any_tick_runs_compiled_as_in_python():
    """after_s = 1e300: a fault tick past int64, never reached; capped in C, as Python's."""
    scenario = _faulty("straight", 2, 6.0, _fault(5, BOTH, 1e300))
    compiled = Trial(scenario)
    compiled.advance(scenario.duration_s)
    assert compiled.runtime.compiled
    python = Trial(scenario, compiled_runtime=False)
    python.advance(scenario.duration_s)
    _assert_same(_outcome(compiled), _outcome(python))
