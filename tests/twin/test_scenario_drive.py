"""The averaged drive travels with the scenario: a scenario can carry it, a run folder
records the one that ran, and that folder reruns to the same bits."""

import dataclasses
import json

import pytest

from kilotwin.models import checks
from kilotwin.models.pace import paced_drive
from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin, load_scenario
from kilotwin.twin.trial import Trial


def _lone(**changes):
    return builtin("straight", 1, 1).replace(controller="open-loop", duration_s=20.0, **changes)


def test_without_a_drive_the_trial_uses_the_levels_fit_at_its_pace():
    scenario = _lone()
    assert Trial(scenario).drive == paced_drive(scenario.fidelity, scenario.pace)


def test_a_scenario_drive_sets_the_lone_modules_speed(tmp_path):
    fitted = paced_drive("planar", "arena")
    half = dataclasses.replace(fitted, forward_speed_m_s=fitted.forward_speed_m_s / 2)
    speeds = {}
    for name, drive in (("fit", None), ("half", half)):
        summary = run(_lone(drive=drive), tmp_path / name).summary
        speeds[name] = summary["net_speed_m_s"]
    assert speeds["half"] / speeds["fit"] == pytest.approx(0.5, abs=0.05)


def test_the_run_folder_records_the_drive_and_reruns_to_the_same_bits(tmp_path):
    first = run(_lone(), tmp_path / "a")
    saved = json.loads((tmp_path / "a" / "scenario.json").read_text())
    assert saved["drive"]["forward_speed_m_s"] == paced_drive("planar", "arena").forward_speed_m_s
    again = run(load_scenario(tmp_path / "a" / "scenario.json"), tmp_path / "b")
    assert again.summary["speed_m_s"] == first.summary["speed_m_s"]
    assert again.summary["net_speed_m_s"] == first.summary["net_speed_m_s"]


def test_a_drive_is_refused_at_the_vibration_level_and_a_bad_field_is_named():
    with pytest.raises(checks.ParameterError, match="drive: the vibration level has no averaged"):
        _lone(fidelity="vibration", cosim_step_s=0.01, drive=paced_drive("planar")).validate()
    bad = dataclasses.replace(paced_drive("planar"), forward_speed_m_s=-0.01)
    with pytest.raises(checks.ParameterError, match="drive.forward_speed_m_s"):
        _lone(drive=bad).validate()
