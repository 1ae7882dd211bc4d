"""One revolution: the trial's sample-by-sample sweep and the measure are one rule."""

import math

import numpy as np
import pytest

from kilotwin.twin.measures import SuccessRule, first_success_sample, trial_measures
from kilotwin.twin.scenario import SuccessConfig, builtin
from kilotwin.twin.trial import StopReason, Trial


def _circle_path(centre: np.ndarray, sense: int) -> tuple[np.ndarray, np.ndarray]:
    """35 deg per sample with a wobble: the turn completes between samples 10 and 11."""
    angles = sense * (np.radians(35.0) * np.arange(14) + 0.05 * np.sin(np.arange(14)))
    return angles, centre + 0.7 * np.column_stack([np.cos(angles), np.sin(angles)])


@pytest.mark.parametrize("sense", [1, -1])
def test_the_rule_fires_on_the_sample_that_completes_the_turn_and_stays_fired(sense):
    success = builtin("circle", 2, 2).success
    angles, com = _circle_path(np.array(success.centre_m), sense)
    rule = SuccessRule(success)
    fired = [rule.reached(x, y) for x, y in com]
    first = fired.index(True)
    assert all(fired[first:]) and not any(fired[:first])
    assert abs(angles[first] - angles[0]) >= 2 * math.pi > abs(angles[first - 1] - angles[0])
    assert first_success_sample(com, success) == first
    t = np.arange(14) * 0.5
    traj = {
        "t_s": t,
        "x_m": np.repeat(com[:, :1], 4, axis=1),
        "y_m": np.repeat(com[:, 1:], 4, axis=1),
    }
    assert trial_measures(traj, 2, 2, success, stopped_early=False)["success_time_s"] == t[first]


def test_a_trial_stops_at_the_sample_the_offline_measure_finds():
    scenario = builtin("straight", 2, 2).replace(controller="open-loop", duration_s=120.0)
    scenario = scenario.replace(success=SuccessConfig(kind="cross_x", x_m=0.44))
    trial = Trial(scenario)
    assert trial.advance(scenario.duration_s) is StopReason.SUCCESS
    traj = trial.recorder.arrays()
    com_x = traj["x_m"].mean(axis=1)
    k = first_success_sample(np.column_stack([com_x, traj["y_m"].mean(axis=1)]), scenario.success)
    assert k == len(com_x) - 1  # the last sample recorded is the first past the line
    assert com_x[k] >= 0.44 > com_x[k - 1]
