"""The DC motor line from datasheet figures: analytic values, round trip, named errors."""

from __future__ import annotations

import math

import pytest

from kilotwin.models.checks import ParameterError
from kilotwin.models.dc_motor import DOOCO_DEV_3408E03, MotorDatasheet
from kilotwin.models.vibration import VibrationParams


def test_resistance_and_back_emf_from_the_sheet():
    sheet = DOOCO_DEV_3408E03
    assert sheet.terminal_resistance_ohm == pytest.approx(3.6 / 0.150, rel=1e-12)  # 24 ohm
    w_run = 9000.0 * 2.0 * math.pi / 60.0
    assert sheet.back_emf_v_s_rad == pytest.approx((3.6 - 0.120 * 24.0) / w_run, rel=1e-12)
    assert sheet.line_slope_n_m_s == pytest.approx(sheet.back_emf_v_s_rad**2 / 24.0, rel=1e-12)


def test_line_passes_through_the_running_point():
    """Torque on the line at the rated speed equals the load the running current carries."""
    sheet = DOOCO_DEV_3408E03
    k, r = sheet.back_emf_v_s_rad, sheet.terminal_resistance_ohm
    torque = k * (sheet.rated_voltage_v - k * sheet.rated_speed_rad_s) / r
    assert torque == pytest.approx(sheet.friction_torque_n_m, rel=1e-12)
    stall = k * sheet.rated_voltage_v / r
    assert stall - sheet.line_slope_n_m_s * sheet.rated_speed_rad_s == pytest.approx(torque)


def test_time_constant_is_inertia_over_slope():
    sheet = DOOCO_DEV_3408E03
    inertia = VibrationParams().rotor_inertia_kg_m2  # the level's own rotor
    assert sheet.mechanical_time_constant_s(inertia) == pytest.approx(0.0116, rel=0.01)


def test_bad_figures_are_named():
    bad = MotorDatasheet(
        rated_voltage_v=-1.0, start_current_a=0.1, running_current_a=0.2, rated_speed_rpm=math.nan
    )
    text = "\n".join(bad.problems())
    assert "rated_voltage_v" in text and "rated_speed_rpm" in text
    with pytest.raises(ParameterError, match="running_current_a"):
        MotorDatasheet(3.0, 0.1, 0.2, 12000.0).validate()
