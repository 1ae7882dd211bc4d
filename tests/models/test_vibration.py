"""Vibration level: parameter checks, model structure, motor speed; gait targets (slow)."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from kilotwin.models import names
from kilotwin.models.checks import ParameterError
from kilotwin.models.fidelity import get_fidelity
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.lattice import build_lattice, compile_model
from kilotwin.models.vibration import VibrationParams

PROBE_PATH = Path(__file__).resolve().parents[2] / "bench" / "vibration_probe.py"


def _probe():
    spec = importlib.util.spec_from_file_location("vibration_probe", PROBE_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return compile_model(build_lattice(1, 1, "vibration"))[0]


def test_default_params_are_valid():
    assert VibrationParams().problems() == []


def test_problems_name_every_bad_field():
    bad = VibrationParams(
        rotor_mass_kg=-1.0,
        no_load_speed_hz=math.nan,
        calibrated_duty=300,
        calibrated_turn_duty=0,
        left_rotor_axis=(0.0, 0.0, 0.0),
        right_motor_xyz_m=(0.0, math.inf, 0.0),
        tip_solimp=(0.99, 0.9, 0.001),
    )
    text = "\n".join(bad.problems())
    for field in (
        "rotor_mass_kg",
        "no_load_speed_hz",
        "calibrated_duty",
        "calibrated_turn_duty",
        "left_rotor_axis",
        "right_motor_xyz_m",
        "tip_solimp",
    ):
        assert field in text
    with pytest.raises(ParameterError, match="rotor_mass_kg"):
        build_lattice(1, 1, "vibration", vibration=bad)


def test_mass_is_preserved(model):
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names.module_body(1))
    assert model.body_subtreemass[body] == pytest.approx(KilobotParams().total_mass_kg, rel=1e-9)


def test_actuators_named_with_duty_range(model):
    for side in ("left", "right"):
        act = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, names.motor_actuator(1, side))
        assert act >= 0
        np.testing.assert_array_equal(model.actuator_ctrlrange[act], [0.0, 255.0])
        assert model.actuator_ctrllimited[act]


def test_seven_by_seven_compiles_with_two_motors_per_module():
    m, xml = compile_model(build_lattice(7, 7, "vibration"))
    assert m.nu == 98 and m.ntendon == 84
    assert 'class="rotor"' in xml


def test_rotors_spin_at_duty_times_no_load_speed(model):
    vib = VibrationParams()
    data = mujoco.MjData(model)
    data.ctrl[:] = 255.0
    for _ in range(round(0.2 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    dofs = [model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in range(model.nu)]
    speed_hz = data.qvel[dofs] / (2 * math.pi)
    np.testing.assert_allclose(speed_hz, vib.no_load_speed_hz, rtol=0.10)


@pytest.mark.slow
def test_straight_speed_and_no_backwards():
    r = _probe().gait(VibrationParams())
    assert r["straight"]["forward_speed_m_s"] == pytest.approx(0.01, rel=0.10)
    assert abs(r["straight"]["turn_rate_deg_s"]) < 5.0
    for case in r.values():
        assert case["forward_speed_m_s"] > 0.0


@pytest.mark.slow
def test_pivot_turns_about_the_rear_leg_on_the_turning_side():
    r = _probe().gait(VibrationParams())
    assert r["left"]["turn_rate_deg_s"] == pytest.approx(45.0, rel=0.10)
    assert r["right"]["turn_rate_deg_s"] == pytest.approx(-45.0, rel=0.10)
    left, right = r["left"], r["right"]
    assert left["leg_rear_left_path_speed_m_s"] < 0.3 * left["centre_path_speed_m_s"]
    assert right["leg_rear_right_path_speed_m_s"] < 0.3 * right["centre_path_speed_m_s"]


@pytest.mark.slow
def test_gait_converges_when_timestep_halves():
    probe = _probe()
    dt = get_fidelity("vibration").timestep_s
    vib = VibrationParams()
    coarse, fine = probe.gait(vib, dt), probe.gait(vib, dt / 2)
    assert fine["straight"]["forward_speed_m_s"] == pytest.approx(
        coarse["straight"]["forward_speed_m_s"], rel=0.10
    )
    assert fine["left"]["turn_rate_deg_s"] == pytest.approx(
        coarse["left"]["turn_rate_deg_s"], rel=0.10
    )


@pytest.mark.slow
def test_no_creep_under_a_small_pull():
    assert _probe().creep(0.005)["speed_m_s"] < 0.5e-3


def test_replace_keeps_validation():
    vib = dataclasses.replace(VibrationParams(), rotor_eccentricity_m=0.0)
    assert any(p.startswith("rotor_eccentricity_m") for p in vib.problems())
