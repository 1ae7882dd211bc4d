"""Module faults: FailedModule semantics, scenario validation, a run with P1's motors off."""

from __future__ import annotations

import numpy as np
import pytest

from kilotwin.controllers.faults import FailedModule
from kilotwin.controllers.rule import RuleController
from kilotwin.models.checks import ParameterError
from kilotwin.twin.scenario import FaultConfig, straight


class FakeFirmware:
    uid, rows, cols = 1, 3, 3
    ticks_per_s = 1 / 0.0328
    kilo_straight_left = kilo_straight_right = kilo_turn_left = kilo_turn_right = 80

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)
        self.kilo_ticks = 0
        self.motors = (0, 0)
        self.spinups = 0

    def set_motors(self, left: int, right: int) -> None:
        self.motors = (left, right)

    def spinup_motors(self) -> None:
        self.spinups += 1

    def set_color(self, rgb: tuple[int, int, int]) -> None:
        pass


def drive(ctrl, fw: FakeFirmware, ticks: int) -> list[tuple[int, int]]:
    out = []
    for _ in range(ticks):
        ctrl.loop(fw)
        out.append(fw.motors)
        fw.kilo_ticks += 1
    return out


def test_motors_off_keeps_duties_at_zero_but_the_program_runs():
    fw = FakeFirmware()
    ctrl = FailedModule(RuleController(), motors_off=True)
    ctrl.setup(fw)
    assert set(drive(ctrl, fw, 200)) == {(0, 0)} and fw.spinups == 0
    assert ctrl.last_decision is not None  # forwarded to the wrapped controller
    assert ctrl.message_tx(fw) is not None  # IR still on


def test_fault_starts_at_after_s():
    fw = FakeFirmware()
    ctrl = FailedModule(RuleController(), motors_off=True, after_s=3.0)
    ctrl.setup(fw)
    before = drive(ctrl, fw, 92)  # ticks 0..91: before 3 s (91.5 ticks)
    assert (80, 80) in before
    assert set(drive(ctrl, fw, 60)) == {(0, 0)}


def test_a_fault_on_a_whole_tick_starts_at_that_tick():
    fw = FakeFirmware()
    period = 1 / fw.ticks_per_s
    ticks = [61, 122, 123, 244, 976, 1, 10, 500]  # the first five round up without care
    assert [
        FailedModule(RuleController(), after_s=k * period).fault_tick(fw) for k in ticks
    ] == ticks
    assert FailedModule(RuleController(), after_s=61.5 * period).fault_tick(fw) == 62
    assert FailedModule(RuleController(), after_s=0.0).fault_tick(fw) == 0


def test_ir_off_is_silent_and_deaf():
    fw = FakeFirmware()
    inner = RuleController()
    ctrl = FailedModule(inner, motors_off=False, ir_off=True)
    ctrl.setup(fw)
    assert ctrl.message_tx(fw) is None
    ctrl.message_rx(fw, bytes([2, 0, 0, 0, 0, 0, 0, 0, 0]), 71)
    assert np.isnan(inner.localiser.raw_matrix()).all()


def test_scenario_rejects_a_fault_outside_the_lattice():
    with pytest.raises(ParameterError, match="faults"):
        straight(3).replace(faults=(FaultConfig(module=10),)).validate()


def test_failed_front_module_is_dragged_not_driven():
    from kilotwin.twin.run import run

    base = straight(3).replace(duration_s=20.0)
    ok = run(base).trajectory
    bad = run(base.replace(faults=(FaultConfig(module=1),))).trajectory
    moved_ok = ok["x_m"][-1] - ok["x_m"][0]
    moved_bad = bad["x_m"][-1] - bad["x_m"][0]
    assert moved_bad[0] < 0.5 * moved_ok[0]  # P1 advances less than half as far
    assert moved_bad[1:].mean() < moved_ok[1:].mean()  # and holds the others back
