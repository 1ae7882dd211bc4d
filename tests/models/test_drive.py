"""Averaged drive: pivot kinematics, bilinear motor mixing, duty mapping, validation."""

import math

import numpy as np
import pytest

from kilotwin.models.drive import DriveParams, drive_twists, duty_fraction, pivot_twists
from kilotwin.models.kilobot import KilobotParams

KB = KilobotParams()


def _point_velocity(twist: np.ndarray, point: tuple[float, float]) -> np.ndarray:
    """Velocity of a body point under a body twist (v_fwd, v_lat, w) at the centre."""
    vx, vy, w = twist
    return np.array([vx - w * point[1], vy + w * point[0]])


def test_single_motor_pivots_about_its_rear_leg():
    left, right = pivot_twists(KB, DriveParams())
    legs = KB.leg_positions_m()
    np.testing.assert_allclose(_point_velocity(left, legs["leg_rear_left"]), 0.0, atol=1e-15)
    np.testing.assert_allclose(_point_velocity(right, legs["leg_rear_right"]), 0.0, atol=1e-15)
    assert left[2] == pytest.approx(math.radians(45.0)) and right[2] == -left[2]
    # the centre moves forward-left on a left turn and forward-right on a right turn, never back
    assert left[0] > 0 and left[1] > 0 and right[0] > 0 and right[1] < 0


def test_bilinear_mixing_corners_and_imbalance():
    drive = DriveParams(forward_speed_m_s=0.01, forward_yaw_rate_rad_s=0.0)
    left, right = pivot_twists(KB, drive)
    s = np.array([0.0, 1.0, 0.0, 1.0, 1.03, 1.0])
    t = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.03])
    twists = drive_twists(s, t, KB, drive)
    np.testing.assert_allclose(twists[0], 0.0)
    np.testing.assert_allclose(twists[1], left)
    np.testing.assert_allclose(twists[2], right)
    np.testing.assert_allclose(twists[3], [0.01, 0.0, 0.0], atol=1e-15)
    # a 3 % stronger left motor turns left at 3 % of the pivot rate, and mirrored
    assert twists[4][2] == pytest.approx(0.03 * math.radians(45.0), rel=1e-9)
    assert twists[5][2] == pytest.approx(-twists[4][2], rel=1e-9)


def test_duty_fraction_has_a_dead_band_and_is_one_at_calibrated_duty():
    drive = DriveParams(dead_duty=20.0, calibrated_duty=80.0)
    np.testing.assert_allclose(
        duty_fraction(np.array([0, 20, 50, 80, 140]), drive), [0, 0, 0.5, 1, 2]
    )


@pytest.mark.parametrize(
    "field,value",
    [
        ("forward_speed_m_s", -0.01),
        ("drag_forward_n_s_per_m", 0.0),
        ("pivot_rate_rad_s", float("nan")),
        ("dead_duty", 90.0),
        ("vibrating_friction", -0.1),
    ],
)
def test_bad_drive_params_are_named(field, value):
    problems = DriveParams(**{field: value}).problems()
    assert any(p.startswith(field) for p in problems), problems
