"""rule-firmware: the authors' ARGoS soft-robot firmware's decisions, case by case as read."""

import math

import pytest

from kilotwin.controllers.base import get_controller
from kilotwin.controllers.geometry import PositionClass as P
from kilotwin.controllers.rule_firmware import FirmwareRuleController, decide_firmware
from kilotwin.controllers.rule_model import Action as A
from kilotwin.controllers.rule_model import Target, mode_thresholds
from kilotwin.controllers.rule_params import RuleParams
from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin

TH = mode_thresholds(RuleParams(), False)
MM, DEG = 0.001, math.radians


def _fw(cls, d, a, target=Target.FORWARD, th=TH):
    d = tuple(None if x is None else x * MM for x in d) + (None,) * (3 - len(d))
    a = tuple(None if x is None else DEG(x) for x in a) + (None,) * (2 - len(a))
    return decide_firmware(cls, d, a, th, target)


@pytest.mark.parametrize(
    "cls,d,a,expected",
    [
        # P1 in band: moves only if a link is shorter than 7 cm (correcting sideways) ...
        (P.P1, (71, 71), (90,), (None, A.STOP)),
        (P.P1, (69, 71), (90,), (None, A.FORWARD)),
        (P.P1, (69, 81), (90,), (A.LEFT, A.FORWARD)),
        (P.P1, (69, 71), (85,), (None, A.FORWARD)),  # 85 is in band (inclusive)
        (P.P1, (69, 71), (84.6,), (None, A.FORWARD)),  # rounded to 85
        # ... below the band it stops if either link is longer, else moves, no correction
        (P.P1, (69, 71), (80,), (None, A.STOP)),
        (P.P1, (69, 85), (80,), (None, A.STOP)),
        (P.P1, (69, 69), (80,), (None, A.FORWARD)),
        # ... above the band it corrects and moves
        (P.P1, (85, 69), (100,), (A.RIGHT, A.FORWARD)),
        # P9: above the band it stops; else corrects and stops on a short front link
        (P.P9, (85, 69), (100,), (None, A.STOP)),
        (P.P9, (85, 69), (90,), (A.RIGHT, A.STOP)),
        (P.P9, (71, 72), (80,), (None, A.FORWARD)),
        (P.P9, (71, 72), (None,), (None, A.FORWARD)),
        (P.P9, (71, 65), (None,), (None, A.STOP)),  # no angle: stop test, no correction
        # P5: Algorithm 2's stop with inclusive bounds; corrects in every branch
        (P.P5, (100, 100), (90, 85), (None, A.STOP)),
        (P.P5, (100, 100), (95, 90), (None, A.STOP)),
        (P.P5, (100, 100), (94, 86), (None, A.FORWARD)),
        (P.P5, (100, 110), (90, 90), (A.LEFT, A.FORWARD)),  # SW - NE >= 1 cm
        # blue: angle first; in band with the diagonal in band no stop test at all
        (P.P3, (105, 60), (90,), (None, A.FORWARD)),
        (P.P3, (95, 60), (90,), (A.RIGHT, A.STOP)),  # short diagonal: away, then stop test
        (P.P3, (95, 72), (90,), (A.RIGHT, A.FORWARD)),
        (P.P3, (105, 60), (100,), (A.RIGHT, A.STOP)),  # angle above: away (diagonal unread)
        (P.P3, (120, 72), (80,), (A.LEFT, A.FORWARD)),  # angle below: towards the centre
        (P.P3, (95, 60), (None,), (A.RIGHT, A.FORWARD)),  # no angle: short diagonal only
        (P.P3, (120, 60), (None,), (None, A.FORWARD)),
        # P2 and P4 never stop
        (P.P2, (95, 60), (100,), (A.RIGHT, A.FORWARD)),
        (P.P4, (95, 60), (100,), (A.LEFT, A.FORWARD)),
        # P6/P8: either front link; P7 after a diagonal correction needs N > 7 cm
        (P.P6, (105, 72, 60), (100,), (A.RIGHT, A.STOP)),
        (P.P8, (105, 60, 72), (80,), (A.RIGHT, A.STOP)),
        (P.P7, (95, None), (90,), (A.LEFT, A.STOP)),  # N missing: stops
        (P.P7, (95, 70), (90,), (A.LEFT, A.STOP)),  # N = 7 cm: stops
        (P.P7, (95, None), (100,), (A.LEFT, A.FORWARD)),  # other branches: N missing moves
    ],
)
def test_cases_as_read(cls, d, a, expected):
    out = _fw(cls, d, a)
    assert (out.correction, out.move) == expected
    assert not out.immediate


def test_p1_without_angle_moves_at_once_and_decides_next_tick():
    out = _fw(P.P1, (None, None), (None,), Target.LEFT)
    assert out == (None, A.FORWARD, True)  # a zero-length slot: forward, the bit kept


def test_immediate_slot_lasts_one_tick_and_keeps_the_bit():
    from .test_rule import FakeFirmware

    fw = FakeFirmware(1, 3, 3)
    ctrl = FirmwareRuleController()
    ctrl.setup(fw)
    ctrl.ark_rx(fw, {"target": "left"})
    start = ctrl._next_slot_tick
    fw.ticks = start
    ctrl.loop(fw)  # nothing known yet: P1 has no angle
    assert ctrl.current_action is A.FORWARD and ctrl.next_wake_tick(fw) == start + 1
    assert ctrl._fresh_target


def test_blue_in_band_without_diagonal_keeps_its_motion():
    assert _fw(P.P3, (None, 60), (90,)) == (None, None, True)


def test_deformed_mode_uses_rules_references():
    th = mode_thresholds(RuleParams(), True)  # white band [35, 45], links 6.14 cm
    assert _fw(P.P1, (62, 62), (40,), th=th) == (None, A.STOP, False)  # 6.2 >= 6.14
    assert _fw(P.P1, (61, 62), (40,), th=th) == (None, A.FORWARD, False)
    assert _fw(P.P3, (45, 60), (140,), th=th) == (None, A.FORWARD, False)  # 4.5 in [4.2, 5.4]


def test_registered_and_runs_a_trial_deterministically():
    assert get_controller("rule-firmware").factory is FirmwareRuleController
    sc = builtin("straight", 3, 3).replace(controller="rule-firmware", duration_s=15.0, seed=4)
    a, b = run(sc), run(sc)
    assert a.trajectory["x_m"].tobytes() == b.trajectory["x_m"].tobytes()
    moved = a.trajectory["x_m"][-1].mean() - a.trajectory["x_m"][0].mean()
    assert 0.01 < moved < 0.3  # it advances, at most the nominal 1 cm/s
    assert a.summary["controller_params"]["p1_bit"] == "one-turn"
