"""Noise draws: statistics of the named parameters, and validation."""

import numpy as np
import pytest

from kilotwin.models.noise import NoiseParams, draw_cycle_noise, draw_motor_gains


def test_gains_have_the_configured_spread():
    noise = NoiseParams(motor_gain_std=0.03, battery_level_std=0.0)
    gains = draw_motor_gains(20000, noise, np.random.default_rng(1))
    assert gains.mean() == pytest.approx(1.0, abs=4 * 0.03 / np.sqrt(40000))
    assert gains.std() == pytest.approx(0.03, rel=0.03)
    # left and right motors are independent
    assert abs(np.corrcoef(gains[:, 0], gains[:, 1])[0, 1]) < 0.03


def test_battery_scales_both_motors_of_a_module():
    noise = NoiseParams(motor_gain_std=0.0, battery_level_mean=0.9, battery_level_std=0.05)
    gains = draw_motor_gains(5000, noise, np.random.default_rng(2))
    np.testing.assert_array_equal(gains[:, 0], gains[:, 1])
    assert gains.mean() == pytest.approx(0.9, abs=0.005)


def test_noise_off_is_exactly_one():
    off = NoiseParams.off()
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(draw_motor_gains(7, off, rng), 1.0)
    np.testing.assert_array_equal(draw_cycle_noise(7, off, rng), 1.0)


@pytest.mark.parametrize(
    "field,value",
    [
        ("motor_gain_std", -0.1),
        ("actuation_noise_period_s", 0.0),
        ("battery_level_mean", float("inf")),
    ],
)
def test_bad_noise_params_are_named(field, value):
    problems = NoiseParams(**{field: value}).problems()
    assert any(p.startswith(field) for p in problems), problems
