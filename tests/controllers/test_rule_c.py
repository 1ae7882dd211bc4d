"""rule-c (controllers/c/rule.c): the same trial as rule-py, to the bit; state copies and
pickles; ``rule`` runs it where a compiler is found, rule-py where none is."""

import os
import pickle

import numpy as np
import pytest

from kilotwin.controllers.c_build import find_compiler
from kilotwin.controllers.rule import LeaderlessRuleController, RuleController
from kilotwin.controllers.rule_c import LeaderlessRuleCController, RuleCController
from kilotwin.models.checks import ParameterError
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import FirmwareParams, MotorCalibration
from kilotwin.twin.run import Trial, run
from kilotwin.twin.scenario import FaultConfig, builtin

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler (cc)")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("KILOTWIN_CACHE", str(tmp_path_factory.getbasetemp() / "kilotwin-cache"))


def _assert_same_trial(scenario, python, compiled):
    a = run(scenario.replace(controller=python))
    b = run(scenario.replace(controller=compiled))
    assert a.trajectory.keys() == b.trajectory.keys()
    for key in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key], err_msg=key)
    assert a.summary["channel"] == b.summary["channel"]
    assert a.events == b.events
    return a


@pytest.mark.parametrize(
    ("name", "rows", "cols", "seconds", "seed"),
    [("straight", 2, 2, 30.0, 0), ("straight", 3, 4, 30.0, 5), ("circle", 3, 3, 40.0, 4)],
)
def test_rule_c_equals_rule(name, rows, cols, seconds, seed):
    result = _assert_same_trial(
        builtin(name, rows, cols).replace(duration_s=seconds, seed=seed), "rule-py", "rule-c"
    )
    assert result.summary["channel"]["delivered"] > 0
    if name == "circle":  # steered by the ARK's bit to P1: counter-clockwise (24 deg in 40 s)
        heading = np.unwrap(result.trajectory["heading_rad"], axis=0)
        assert np.degrees(heading[-1] - heading[0]).mean() > 10.0


def test_rule_c_equals_rule_with_deformation_and_a_fault():
    # the stopped centre module holds the lattice back: P1 passes 0.6 m at 114.5 s at the
    # arena pace (within 30 s at 1 cm/s)
    scenario = builtin("deform", 3, 3).replace(
        duration_s=120.0, seed=1, faults=(FaultConfig(module=5, motors_off=True, after_s=10.0),)
    )
    result = _assert_same_trial(scenario, "rule-py", "rule-c")
    assert [e["message"] for e in result.events if e["kind"] == "ark"] == [{"deform": True}]


def test_rule_leaderless_c_equals_rule_leaderless():
    _assert_same_trial(
        builtin("circle", 3, 3).replace(duration_s=20.0, seed=2),
        "rule-leaderless-py",
        "rule-leaderless-c",
    )


@pytest.mark.parametrize("p1_bit", ["hold", "first-assessment"])
def test_rule_c_equals_rule_under_each_p1_bit_reading(p1_bit):
    scenario = builtin("circle", 3, 3).replace(
        duration_s=30.0, seed=4, controller_params={"p1_bit": p1_bit}
    )
    result = _assert_same_trial(scenario, "rule-py", "rule-c")
    assert result.summary["controller_params"]["p1_bit"] == p1_bit
    heading = np.unwrap(result.trajectory["heading_rad"][:, 0])
    # the bit steers P1, who alone hears it, under either reading: left turns dominate on
    # the circle (P1 turns 33 and 39 deg; since bodies collide the held bit's lattice can
    # jam, so the lattice's mean heading is no longer a fair measure of the bit)
    assert np.degrees(heading[-1] - heading[0]) > 5.0


def test_rule_c_p1_bit_reading_changes_the_trial_and_is_checked():
    scenario = builtin("circle", 3, 3).replace(duration_s=10.0, seed=4, controller="rule-c")
    default = run(scenario).trajectory["x_m"]
    hold = run(scenario.replace(controller_params={"p1_bit": "hold"})).trajectory["x_m"]
    assert not np.array_equal(default, hold)
    with pytest.raises(ParameterError, match="p1_bit: expected one of hold, one-turn"):
        Trial(scenario.replace(controller_params={"p1_bit": "sometimes"}))


def test_rule_c_takes_parameters_as_rule_does():
    scenario = builtin("straight", 2, 3).replace(
        duration_s=20.0, controller_params={"alpha_deg": 20.0, "white_side_band_cm": 0.5}
    )
    _assert_same_trial(scenario, "rule-py", "rule-c")
    with pytest.raises((ParameterError, TypeError)):
        Trial(scenario.replace(controller="rule-c", controller_params={"no_such": 1}))


def test_rule_c_state_restores_bit_identically_after_a_pickle():
    scenario = builtin("straight", 3, 3).replace(duration_s=30.0, seed=3, controller="rule-c")
    trial = Trial(scenario)
    for _ in range(500):
        trial.sample_and_command(trial.world.time_s)
        trial.step()
    saved = pickle.dumps(trial.get_state())
    for _ in range(700):
        trial.sample_and_command(trial.world.time_s)
        trial.step()
    first = (trial.world.module_xy_m().copy(), trial.runtime.kilo_ticks().copy())
    trial.set_state(pickle.loads(saved))
    for _ in range(700):
        trial.sample_and_command(trial.world.time_s)
        trial.step()
    np.testing.assert_array_equal(trial.world.module_xy_m(), first[0])
    np.testing.assert_array_equal(trial.runtime.kilo_ticks(), first[1])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "rows", "cols", "seconds", "seed"),
    [("straight", 7, 7, 60.0, 0), ("deform", 4, 4, 300.0, 1), ("circle", 3, 3, 200.0, 2)],
)
def test_rule_c_equals_rule_on_the_protocols(name, rows, cols, seconds, seed):
    _assert_same_trial(
        builtin(name, rows, cols).replace(duration_s=seconds, seed=seed), "rule-py", "rule-c"
    )


# --- `rule` runs rule-c where a compiler is found (issue 28 item 3) -----------------------


def _built(controller):
    """The class each module of a trial of ``controller`` runs (a failed module's inner one)."""
    runtime = Trial(builtin("straight", 2, 2).replace(controller=controller)).runtime
    return {type(getattr(c, "inner", c)) for c in map(runtime.controller, range(runtime.n))}


@pytest.mark.parametrize(
    ("rows", "faults"),
    [(3, ()), (2, (FaultConfig(module=2, motors_off=True, ir_off=True, after_s=4.0),))],
)
def test_rule_runs_its_c_build_and_gives_rule_py_s_trial_to_the_bit(rows, faults):
    scenario = builtin("straight", rows, rows).replace(duration_s=20.0, seed=6, faults=faults)
    assert _built("rule") == {RuleCController}
    assert _built("rule-py") == {RuleController}
    py = _assert_same_trial(scenario, "rule-py", "rule").summary
    c = run(scenario.replace(controller="rule")).summary
    assert py["channel"]["delivered"] > 0
    assert (c["controller"], py["controller"]) == ("rule", "rule-py")  # the name given
    assert c["controller_params"] == py["controller_params"]  # effective_params: every field
    assert c["slots"] == py["slots"]
    if faults:  # a failed module runs on the compiled runtime too (after the first window)
        trial = Trial(scenario.replace(controller="rule"))
        trial.advance(1.0)
        assert trial.runtime.compiled


def test_rule_leaderless_runs_its_c_build():
    assert _built("rule-leaderless") == {LeaderlessRuleCController}
    assert _built("rule-leaderless-py") == {LeaderlessRuleController}


def test_unequal_clocks_give_the_same_modules_on_either_build():
    """Clocks that differ (clock_rate_std > 0): rule-c's modules (on the compiled runtime)
    equal rule-py's to the bit (duties, LEDs, ticks, channel, slots)."""
    cal = MotorCalibration(straight_left=80, straight_right=75, turn_left=90, turn_right=85)
    pos = 0.034 * np.indices((3, 3)).reshape(2, -1).T.astype(float)
    traces = []
    for cls in (RuleController, RuleCController):
        rt = FirmwareRuntime(
            [cls() for _ in range(9)],
            [cal] * 9,
            rows=3,
            cols=3,
            seed=11,
            params=FirmwareParams(clock_rate_std=0.02),
        )
        duties = []
        for k in range(1, 6001):  # 30 s in 5 ms steps, an ARK bit to P1 every 2 s
            t = 0.005 * k
            if k % 400 == 0:
                rt.send_ark(0, {"target": "left" if k % 800 else "right"})
            rt.advance(t, pos)
            if k % 20 == 0:
                duties.append(rt.duties(t).copy())
        assert rt.compiled == (cls is RuleCController)
        slots = [rt.controller(m).slot_counts for m in range(9)]
        traces.append((np.array(duties), rt.kilo_ticks(), rt.colors(), rt.channel.stats, slots))
    python, compiled = traces
    assert np.ptp(python[0][:, :, 0]) > 0  # the motors changed
    np.testing.assert_array_equal(python[0], compiled[0])
    np.testing.assert_array_equal(python[1], compiled[1])
    np.testing.assert_array_equal(python[2], compiled[2])
    assert python[3] == compiled[3] and python[3].delivered > 100
    assert python[4] == compiled[4]


@pytest.mark.slow
def test_an_fmu_of_rule_runs_on_a_host_without_a_compiler(tmp_path):
    """The FMU's Python picks the build where it runs: without a compiler (CC names none,
    an empty cache) ``rule`` is rule-py there, and the host reads rule-c's numbers."""
    from kilotwin.twin.fmu.build import export_fmu, loader_problems
    from kilotwin.twin.fmu.host import run_host

    if loader_problems():
        pytest.skip(f"no self-loading FMU binary here: {loader_problems()}")
    fmu = export_fmu(builtin("circle", 2, 2).replace(duration_s=4.0), tmp_path / "c22.fmu")
    names = ("com_x_m", "com_y_m", "heading_rad")
    with_cc = run_host(fmu, 0.5, 4, 5, names)
    env = {**os.environ, "CC": "no-such-cc", "KILOTWIN_CACHE": str(tmp_path / "empty")}
    without = run_host(fmu, 0.5, 4, 5, names, env=env)
    assert with_cc.returncode == 0, with_cc.stderr[-2000:]
    assert without.returncode == 0, without.stderr[-2000:]
    assert not (tmp_path / "empty" / "programs").exists()  # nothing was compiled there
    np.testing.assert_array_equal(np.array(with_cc.rows), np.array(without.rows))
    assert with_cc.rows[-1][1] != with_cc.rows[0][1]  # the robot moved


def test_a_saved_state_is_restored_where_its_build_is_not(tmp_path, monkeypatch):
    """A state carries no path into one machine's cache: restored with another cache it
    builds rule.c there and goes on to the bit; where it cannot be built, the error names
    the controller and the Python build."""
    scenario = builtin("straight", 2, 2).replace(controller="rule", duration_s=2.0)
    first = Trial(scenario)
    first.advance(0.5)
    blob = pickle.dumps(first.get_state())
    assert b"/programs/rule-" not in blob  # no path of this machine's build
    elsewhere = tmp_path / "elsewhere"
    monkeypatch.setenv("KILOTWIN_CACHE", str(elsewhere))
    assert not elsewhere.exists()
    state = pickle.loads(blob)  # before any trial there: the restore itself builds rule.c
    assert list((elsewhere / "programs").glob("rule-*.so"))
    second = Trial(scenario)
    second.set_state(state)
    first.advance(1.5)
    second.advance(1.5)
    assert first.world.data.qpos.tobytes() == second.world.data.qpos.tobytes()
    monkeypatch.setenv("CC", "no-such-cc")
    monkeypatch.setenv("KILOTWIN_CACHE", str(tmp_path / "empty"))
    with pytest.raises(ParameterError, match=r"'rule-c'[\s\S]*'rule-py' runs the same rule"):
        pickle.loads(blob)
