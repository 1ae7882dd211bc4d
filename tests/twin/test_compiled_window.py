"""twin/c/window.c (twin/compiled_window.py): the whole co-simulation step in C, equal to
the Python steps to the bit on lattices at every level, with noise, ARK, restores and
the cases it hands back to Python (a growing channel, divergences, a full inbox)."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from kilotwin.models.noise import NoiseParams
from kilotwin.twin import compiled_window
from kilotwin.twin.compiled_window import CompiledWindow
from kilotwin.twin.scenario import FaultConfig, LightConfig, builtin
from kilotwin.twin.trial import Trial
from kilotwin.twin.world import Divergence

pytestmark = pytest.mark.skipif(
    not compiled_window.compiled_window_available(), reason="twin/c/window.c does not build here"
)


def _scenario(protocol: str, rows: int, seconds: float, **changes):
    sc = builtin(protocol, rows, rows).replace(controller="rule-c", seed=3, duration_s=seconds)
    return sc.replace(**changes)


def _outcome(trial: Trial) -> dict:
    """Everything a trial leaves that the two paths must agree on."""
    world, runtime = trial.world, trial.runtime
    n = trial.layout.n_modules
    return {
        "qpos": world.data.qpos.tobytes(),
        "qvel": world.data.qvel.tobytes(),
        "ctrl": world.data.ctrl.tobytes(),
        "friction": (world.model.dof_frictionloss.tobytes(), world.model.geom_friction.tobytes()),
        "drag": (world.model.actuator_gainprm.tobytes(), world.model.actuator_biasprm.tobytes()),
        "recorded": {k: v.tobytes() for k, v in trial.recorder.arrays().items()},
        "ticks": runtime.kilo_ticks().tobytes(),
        "duties": world._duties.tobytes(),
        "last": world.motors._last_rows,
        "vibrating": getattr(world.motors, "_vibrating", None),
        "noise": (world.motors.cycle_noise.tobytes(), world.motors._next_cycle_s),
        "rng": world.motors.rng.bit_generator.state,
        "channel": dataclasses.asdict(runtime.channel.stats),
        "channel_time": (runtime.channel.time_s, runtime.channel._cbusy, runtime.time_s),
        "slots": [runtime.controller(m).slot_counts for m in range(n)],
        "events": trial.events,
    }


def _python_steps(monkeypatch) -> list[int]:
    """Count the mj_step calls made from Python (the compiled steps make theirs in C)."""
    calls = [0]
    bare = mujoco.mj_step

    def counting(model, data, nstep=1):
        calls[0] += 1
        bare(model, data, nstep)

    monkeypatch.setattr(mujoco, "mj_step", counting)
    return calls


@pytest.mark.parametrize(
    "protocol, rows, seconds, changes",
    [
        ("straight", 3, 20.0, {}),  # noise drawn every 0.5 s, inside the compiled steps
        ("deform", 3, 30.0, {}),  # ARK's deform message halfway
        ("circle", 3, 15.0, {"controller": "rule-leaderless-c"}),  # ARK's bits every sample
        ("straight", 2, 4.0, {"fidelity": "contact"}),  # free joints, two physics steps each
        ("straight", 3, 10.0, {"cosim_step_s": 0.02}),  # two planar steps per co-sim step
        ("straight", 3, 12.0, {"faults": (FaultConfig(5, True, False, 6.0),)}),  # motors off
        ("circle", 3, 12.0, {"faults": (FaultConfig(2, True, True, 0.0),)}),  # and IR off
    ],
)
def test_equal_to_the_python_steps_to_the_bit(monkeypatch, protocol, rows, seconds, changes):
    scenario = _scenario(protocol, rows, seconds, **changes)
    python = Trial(scenario, compiled_window=False)
    python.advance(scenario.duration_s)
    calls = _python_steps(monkeypatch)
    fast = Trial(scenario)
    fast.advance(scenario.duration_s)
    assert fast._window is not None and python._window is None
    steps = round(scenario.duration_s / scenario.cosim_step_s)
    assert calls[0] < 0.02 * steps  # nearly every step ran in C (the first few in Python)
    assert _outcome(fast) == _outcome(python)
    assert fast.runtime.channel.stats.delivered > 50  # messages went round


@pytest.mark.slow
def test_equal_at_the_vibration_level():
    noise = NoiseParams(actuation_noise_period_s=0.1, actuation_noise_std=2.0)  # clipped at 0
    scenario = _scenario("straight", 2, 0.45, fidelity="vibration", noise=noise)
    fast, python = Trial(scenario), Trial(scenario, compiled_window=False)
    for trial in (fast, python):
        trial.advance(scenario.duration_s)
    assert fast._window is not None
    assert _outcome(fast) == _outcome(python)


def test_a_restored_state_goes_on_to_the_bit_either_way():
    scenario = _scenario("deform", 3, 24.0)
    whole = Trial(scenario)
    whole.advance(12.0)
    state = whole.get_state()
    whole.advance(24.0)
    for window in (True, False):
        again = Trial(scenario, compiled_window=window)
        again.advance(3.0)  # somewhere else first: the restore must overwrite all of it
        again.set_state(state)
        again.advance(24.0)
        a, b = _outcome(whole), _outcome(again)
        for key in ("qpos", "qvel", "ctrl", "ticks", "duties", "noise", "rng", "channel_time"):
            assert a[key] == b[key], key


def test_python_steps_between_compiled_ones_stay_equal():
    """A step taken in Python (an FMU's duty override, a user's trial.step()) between
    compiled ones: each side takes the other's writes."""
    scenario = _scenario("straight", 3, 12.0)
    mixed, python = Trial(scenario), Trial(scenario, compiled_window=False)
    override = np.full((9, 2), -1.0)
    override[4] = (0.0, 0.0)  # the middle module's motors held off for one step
    for trial in (mixed, python):
        trial.advance(4.0)
        trial.advance(4.01, duty_override=override)
        trial.advance(6.0)
        trial.step()
        trial.advance(12.0)
    assert _outcome(mixed) == _outcome(python)


def test_progress_is_reported_up_to_the_last_step():
    scenario = _scenario("straight", 2, 3.0)
    trial = Trial(scenario)
    seen = []
    trial.advance(3.0, on_step=lambda k, n: seen.append((k, n)))
    assert seen[-1] == (300, 300)
    assert all(a[0] < b[0] for a, b in zip(seen, seen[1:], strict=False))  # increasing


def _diverged(window: bool, harm) -> tuple:
    """The divergence of a trial harmed by ``harm(trial)`` at 1 s, and its progress."""
    trial = Trial(_scenario("straight", 2, 5.0), compiled_window=window)
    trial.advance(1.0)
    harm(trial)
    seen = []
    with pytest.raises(Divergence) as err:
        trial.advance(5.0, on_step=lambda k, n: seen.append(k))
    return err.value.t_s, str(err.value), seen[-1] if seen else None


def _far(trial: Trial) -> None:
    trial.world.data.qpos[0] += 0.5  # module 1 half a metre away: its springs break


def _spin(trial: Trial) -> None:
    trial.world.data.qpos[trial.world.motors.aim.yaw_qpos[2]] = 3.0e5  # a run-away spin


def _blow_up(trial: Trial) -> None:
    trial.world.data.qvel[0] = np.nan


@pytest.mark.parametrize("harm", [_far, _spin, _blow_up])
def test_a_divergence_is_named_and_reported_at_the_same_step(harm):
    fast, python = _diverged(True, harm), _diverged(False, harm)
    assert fast == python  # time, words and the last step reported done
    words = {_far: r"spring 1-\d stretched to", _spin: "module 3.*past the drive aim's"}
    assert re.search(words.get(harm, "non-finite"), fast[1])


def test_a_lagging_tracker_catches_up_one_sample_per_step():
    """After steps taken without sampling (Trial.step), the tracker samples once per step
    until it is due no more, on either path."""
    recorded = []
    for window in (True, False):
        trial = Trial(_scenario("straight", 2, 5.0), compiled_window=window)
        trial.advance(0.5)
        for _ in range(150):
            trial.step()
        trial.advance(4.0)
        recorded.append({k: v.tobytes() for k, v in trial.recorder.arrays().items()})
    assert recorded[0] == recorded[1]


def test_the_fmu_speed_is_sampled_at_the_same_steps():
    from kilotwin.twin.fmu.session import TwinSession

    outputs = []
    for window in (True, False):
        overhead = dataclasses.replace(builtin("straight", 3, 3).overhead, tracker_period_s=0.4)
        session = TwinSession(_scenario("straight", 3, 20.0, overhead=overhead))
        session.trial._window_wanted = window
        for _ in range(4):
            session.advance(2.0)
        outputs.append(dict(session.outputs))
    assert outputs[0] == outputs[1]
    assert outputs[0]["speed_m_s"] > 0.001


def test_a_full_inbox_is_the_same_error_either_way():
    messages = []
    for window in (True, False):
        trial = Trial(_scenario("straight", 2, 5.0), compiled_window=window)
        trial.advance(1.0)
        compiled = trial.runtime._compiled
        compiled.struct.inbox_cap = 1  # room for one item: a delivery behind it overflows
        with pytest.raises(RuntimeError, match=r"module \d's inbox is full") as err:
            while trial.world.time_s < 5.0:  # an ARK message waits in module 2's inbox
                if not compiled.arrays["inbox_n"][1]:
                    trial.runtime.send_ark(1, {"target": "left"})
                trial.advance(trial.world.time_s + 0.01)
        assert isinstance(trial._window, CompiledWindow) == window
        messages.append((str(err.value), trial.world.time_s))
    assert messages[0] == messages[1]


@pytest.mark.parametrize(
    "changes, why",
    [
        ({"controller": "rule-py"}, "not every module runs the same compiled controller"),
        ({"lights": (LightConfig(xy_m=(0.3, 1.0)),)}, r"\[\[lights\]\]"),
    ],
)
def test_required_where_it_cannot_run_says_why(changes, why):
    with pytest.raises(RuntimeError, match=f"compiled_window=True.*{why}"):
        Trial(_scenario("straight", 2, 1.0, **changes), compiled_window=True)
    with pytest.raises(RuntimeError, match=r"compiled_window=True\): compiled_runtime=False"):
        Trial(_scenario("straight", 2, 1.0), compiled_window=True, compiled_runtime=False)


def test_off_where_asked_or_where_python_must_step():
    scenario = _scenario("straight", 2, 1.0)
    assert Trial(scenario, compiled_window=False)._window_now() is None
    lit = Trial(scenario.replace(lights=(LightConfig(xy_m=(0.3, 1.0)),)))
    lit.advance(1.0)  # each step reads the light at the module: Python's
    assert lit._window is None
    python_rule = Trial(scenario.replace(controller="rule-py"))
    python_rule.advance(1.0)  # no compiled runtime: no compiled steps
    assert python_rule._window is None


def _raising_control(model, data):
    raise ValueError("made up in a control callback")


@pytest.mark.parametrize("window", [True, False])
def test_an_error_inside_mj_step_is_raised_as_the_bindings_raise_it(window):
    """A MuJoCo callback that raises ends the step through mju_error: window.c's guard
    catches it (MuJoCo's own handler would end the process), puts the handler back, and
    the callback's exception is raised, at the same step as on the Python path."""
    trial = Trial(_scenario("straight", 2, 3.0), compiled_window=window)
    trial.advance(1.0)
    mujoco.set_mjcb_control(_raising_control)
    try:
        with pytest.raises(ValueError, match="made up in a control callback"):
            trial.advance(3.0)
    finally:
        mujoco.set_mjcb_control(None)
    assert trial.world.time_s == pytest.approx(1.0, abs=1e-9)
    if window:  # what mju_error said, and the stop that raises it without a Python cause
        assert trial._window.struct.mujoco_error
        with pytest.raises(mujoco.FatalError):
            trial._window.raise_stop(compiled_window.Stop.MUJOCO)
    trial.advance(1.5)  # the handler is MuJoCo's again, the steps go on
    assert trial.world.time_s == pytest.approx(1.5, abs=1e-9)


def test_the_time_only_step_advances_the_time_and_moves_nothing():
    """window.c's win_time_only_step (bench/twin_overhead.py --no-physics) in place of
    mj_step: the time goes on by whole steps, the modules stay where they are."""
    import ctypes

    trial = Trial(_scenario("straight", 2, 3.0))
    trial.advance(1.0)
    window = trial._window
    window.struct.mj_step = ctypes.cast(window.lib.win_time_only_step, ctypes.c_void_p).value
    qpos, delivered = trial.world.data.qpos.copy(), trial.runtime.channel.stats.delivered
    trial.advance(2.0)
    assert trial.world.time_s == pytest.approx(2.0, abs=1e-9)
    assert trial.world.data.qpos.tobytes() == qpos.tobytes()
    assert trial.runtime.channel.stats.delivered > delivered  # the firmware went on
