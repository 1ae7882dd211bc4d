"""twin/c/runtime.c (twin/compiled_runtime.py): the firmware runtime compiled for rule-c,
equal to the Python runtime to the bit, on lattices, with ARK, deformation, restores,
duty overrides and hand-backs; and the cases it leaves to Python."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kilotwin.controllers.faults import FailedModule
from kilotwin.controllers.rule_c import RuleCController
from kilotwin.twin import compiled_runtime
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import MotorCalibration
from kilotwin.twin.scenario import FaultConfig, builtin
from kilotwin.twin.trial import Trial

pytestmark = pytest.mark.skipif(
    compiled_runtime._library() is None, reason="no C compiler for twin/c/runtime.c"
)


def _scenario(protocol: str, rows: int, seed: int, seconds: float, controller: str = "rule-c"):
    sc = builtin(protocol, rows, rows)
    return sc.replace(controller=controller, seed=seed, duration_s=seconds)


def _outcome(trial: Trial) -> dict:
    """Everything a trial leaves that the two runtimes must agree on."""
    n = trial.layout.n_modules
    return {
        "qpos": trial.world.data.qpos.copy(),
        "recorded": trial.recorder.arrays(),
        "ticks": trial.runtime.kilo_ticks(),
        "duties": trial.runtime.duties(trial.world.time_s),
        "channel": dataclasses.asdict(trial.runtime.channel.stats),
        "slots": [trial.runtime.controller(m).slot_counts for m in range(n)],
        "events": trial.events,
    }


def _assert_same(a: dict, b: dict) -> None:
    assert np.array_equal(a["qpos"], b["qpos"])
    assert a["recorded"].keys() == b["recorded"].keys()
    for key in a["recorded"]:
        assert np.array_equal(a["recorded"][key], b["recorded"][key]), key
    for key in ("ticks", "duties"):
        assert np.array_equal(a[key], b[key]), key
    for key in ("channel", "slots", "events"):
        assert a[key] == b[key], key


def _run(scenario, compiled: bool, until_s: float | None = None) -> Trial:
    trial = Trial(scenario, compiled_runtime=compiled)
    trial.advance(scenario.duration_s if until_s is None else until_s)
    return trial


@pytest.mark.parametrize(
    "protocol, rows, seed, seconds, controller",
    [
        ("straight", 3, 0, 20.0, "rule-c"),
        ("straight", 4, 3, 12.0, "rule-c"),
        ("deform", 3, 1, 40.0, "rule-c"),  # ARK's deform message halfway
        ("circle", 3, 2, 30.0, "rule-c"),  # ARK's target bits every sample
        ("circle", 2, 5, 20.0, "rule-leaderless-c"),  # the bit to every module
    ],
)
def test_equal_to_the_python_runtime_to_the_bit(protocol, rows, seed, seconds, controller):
    scenario = _scenario(protocol, rows, seed, seconds, controller)
    compiled = _run(scenario, True)
    assert compiled.runtime.compiled  # it ran, not the Python path
    python = _run(scenario, False)
    assert not python.runtime.compiled
    _assert_same(_outcome(compiled), _outcome(python))
    assert compiled.runtime.channel.stats.delivered > 0  # messages went round
    if protocol != "straight":
        assert any(e["kind"] == "ark" for e in compiled.events) or protocol == "circle"


def test_engages_after_every_module_has_started():
    trial = Trial(_scenario("straight", 3, 0, 1.0), compiled_runtime=True)
    assert not trial.runtime.compiled  # setup runs in Python, at each module's first tick
    trial.advance(0.05)  # past the first window: every module has ticked once
    assert trial.runtime.compiled


def test_get_state_and_restore_continue_to_the_bit():
    scenario = _scenario("circle", 3, 4, 16.0)
    straight_through = _run(scenario, True)
    trial = _run(scenario, True, until_s=7.3)
    saved = trial.get_state()
    assert trial.runtime.compiled  # get_state reads the compiled state, it goes on
    trial.advance(scenario.duration_s)
    assert np.array_equal(trial.world.data.qpos, straight_through.world.data.qpos)
    trial.set_state(saved)  # back to 7.3 s: in Python until the next step compiles again
    trial.advance(scenario.duration_s)
    assert trial.runtime.compiled
    assert np.array_equal(trial.world.data.qpos, straight_through.world.data.qpos)
    reference = _run(scenario, False, until_s=7.3)
    reference.set_state(saved)  # the compiled runtime's state, continued in Python
    reference.advance(scenario.duration_s)
    assert np.array_equal(reference.world.data.qpos, straight_through.world.data.qpos)


def test_duty_override_and_firmware_access_as_in_python():
    scenario = _scenario("straight", 3, 6, 8.0)
    results = []
    for compiled in (True, False):
        trial = Trial(scenario, compiled_runtime=compiled)
        trial.advance(2.0)
        override = np.full((9, 2), -1)
        override[4] = 0  # the centre module's motors off for a second (the FMU's input)
        trial.advance(3.0, duty_override=override)
        assert trial.runtime.firmware(0).kilo_ticks > 0  # hands the state back to Python
        assert not trial.runtime.compiled
        trial.advance(scenario.duration_s)
        assert trial.runtime.compiled == compiled  # ... and takes it again
        results.append(_outcome(trial))
    _assert_same(*results)


def test_left_to_python_where_it_cannot_run():
    # a fault around a Python controller, and two faults around one module (a wrapper
    # around a wrapper): no compiled interface underneath
    twice = (FaultConfig(module=2, after_s=1.0), FaultConfig(module=2, ir_off=True))
    for controller, faults in (("rule-py", (FaultConfig(module=2),)), ("rule-c", twice)):
        faulty = _scenario("straight", 3, 0, 1.0, controller).replace(faults=faults)
        trial = Trial(faulty)
        trial.advance(0.5)
        assert isinstance(trial.runtime.controller(1), FailedModule)
        assert not trial.runtime.compiled
        assert "same compiled controller" in trial.runtime.compiled_unsupported()
    python_rule = Trial(_scenario("straight", 3, 0, 1.0, controller="rule-py"))
    python_rule.advance(0.5)
    assert not python_rule.runtime.compiled
    with pytest.raises(
        RuntimeError, match=r"compiled=True\): not every module runs the same compiled"
    ):
        Trial(faulty, compiled_runtime=True)


def _bare_runtime(n: int = 4) -> FirmwareRuntime:
    cal = MotorCalibration(70, 70, 70, 70)
    return FirmwareRuntime(
        [RuleCController() for _ in range(n)], [cal] * n, rows=2, cols=2, seed=3, compiled=True
    )


def test_bad_ark_message_is_named_and_a_full_inbox_is_an_error():
    runtime = _bare_runtime()
    positions = np.array([[0.0, 0.0], [0.031, 0.0], [0.0, 0.031], [0.031, 0.031]])
    runtime.advance(0.05, positions)
    assert runtime.compiled
    with pytest.raises(ValueError, match="ARK target: expected 'left', 'right' or 'forward'"):
        runtime.send_ark(0, {"target": "up"})
    with pytest.raises(ValueError, match="ARK deform: expected True or False"):
        runtime.broadcast_ark({"deform": 1})
    for _ in range(compiled_runtime.INBOX_ROOM):
        runtime.send_ark(1, {"target": "left"})
    with pytest.raises(RuntimeError, match="module 2's inbox is full"):
        runtime.send_ark(1, {"target": "left"})


def test_a_channel_that_must_grow_its_room_on_air_as_in_python():
    from kilotwin.twin import channel as channel_module

    scenario = _scenario("straight", 4, 2, 3.0)
    results = []
    # the compiled steps (twin/c/window.c) hand that step back to Python, which grows it
    for compiled, window in ((True, True), (True, False), (False, False)):
        trial = Trial(scenario, compiled_runtime=compiled, compiled_window=window)
        channel = trial.runtime.channel
        # room for one transmission on air: the first busy window asks the kernel for more
        channel._cstate = channel_module._new_state(channel_module._kernel(), channel.n, 1)
        trial.advance(scenario.duration_s)
        assert channel_module._state_cap(channel._cstate) > 1  # it grew
        assert trial.runtime.compiled == compiled
        assert (trial._window is not None) == window
        results.append(_outcome(trial))
    _assert_same(results[0], results[2])
    _assert_same(results[1], results[2])


def _drifting_runtime(std: float, compiled: bool, seed: int = 11) -> FirmwareRuntime:
    """3 x 3 rule-c modules whose clocks differ by ``std``, the centre one failing at 8 s."""
    from kilotwin.twin.module_firmware import FirmwareParams

    cal = MotorCalibration(80, 75, 90, 85)
    controllers = [RuleCController() for _ in range(9)]
    controllers[4] = FailedModule(controllers[4], motors_off=True, ir_off=True, after_s=8.0)
    return FirmwareRuntime(
        controllers,
        [cal] * 9,
        rows=3,
        cols=3,
        seed=seed,
        params=FirmwareParams(clock_rate_std=std),
        compiled=None if compiled else False,
    )


def _drive(runtime: FirmwareRuntime, k0: int, k1: int) -> list[np.ndarray]:
    """5 ms steps k0 + 1 .. k1 with duty reports, an ARK bit to P1 every 2 s; the duties
    every 0.1 s."""
    positions = 0.034 * np.indices((3, 3)).reshape(2, -1).T.astype(float)
    duties = []
    for k in range(k0 + 1, k1 + 1):
        t = 0.005 * k
        if k % 400 == 0:
            runtime.send_ark(0, {"target": "left" if k % 800 else "right"})
        runtime.advance(t, positions)
        runtime.duty_updates(t)
        if k % 20 == 0:
            duties.append(runtime.duties(t).copy())
    return duties


def _runtime_state(runtime: FirmwareRuntime) -> tuple:
    saved = runtime.get_state()
    inner = [getattr(c, "inner", c) for c in saved["controllers"]]
    fws = [
        (fw.kilo_ticks, fw.now_s, fw._left, fw._right, fw._spin_end_s) for fw in saved["firmware"]
    ]
    return (
        dataclasses.asdict(saved["runtime"]),
        [(c._state.raw, c._wake) for c in inner],
        fws,
        saved["controllers"][4].stopped,
        dataclasses.asdict(saved["channel"].stats),
    )


@pytest.mark.parametrize("std, seed", [(0.02, 11), (0.09, 11), (0.099, 5)])
def test_unequal_clocks_run_compiled_equal_to_the_python_runtime(std, seed):
    """Each window's ticks listed per module (a fast clock ticks twice in some, a slow one
    not at all) in (time, module) order, as TickSchedule.next_slot lists them; with a
    fault, ARK bits and a restore halfway."""
    compiled, python = _drifting_runtime(std, True, seed), _drifting_runtime(std, False, seed)
    traces = [_drive(runtime, 0, 2000) for runtime in (compiled, python)]
    assert compiled.compiled and compiled.compiled_unsupported() is None
    assert _runtime_state(compiled) == _runtime_state(python)
    saved = compiled.get_state()
    for runtime, trace in zip((compiled, python), traces, strict=True):
        trace += _drive(runtime, 2000, 4000)
    assert np.array_equal(traces[0], traces[1])
    assert np.ptp(np.array(traces[0])[:, :, 0]) > 0  # the motors changed
    end = _runtime_state(compiled)
    assert end == _runtime_state(python)
    assert np.ptp(compiled.kilo_ticks()) > 10  # the clocks drifted apart
    assert compiled.channel.stats.delivered > 100
    for restored in (compiled, python):  # halfway again, in either runtime
        restored.set_state(saved)
        _drive(restored, 2000, 4000)
        assert _runtime_state(restored) == end
