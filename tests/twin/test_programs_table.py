"""[[programs]]: one C program for some modules, the scenario's controller for the rest
(issue 29 item 4)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from kilotwin.models.checks import ParameterError
from kilotwin.twin.run import run
from kilotwin.twin.scenario import load_scenario, scenario_from_mapping

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")

BLINK = Path(__file__).resolve().parents[2] / "examples" / "kilobot" / "blink_forward.c"
GREEN = (0, 1, 0)


def _scenario(programs, controller="open-loop"):
    return scenario_from_mapping(
        {
            "base": "straight",
            "controller": controller,
            "duration_s": 6.0,
            "lattice": {"rows": 2, "cols": 2},
            "programs": programs,
        }
    )


def test_the_listed_modules_run_the_program_and_the_others_the_controller(tmp_path):
    scenario = _scenario([{"file": str(BLINK), "modules": [1, 4]}])
    result = run(scenario, tmp_path / "a")
    with np.load(tmp_path / "a" / "trajectory.npz") as traj:
        lit = traj["led_rgb"].max(axis=0)
    assert [tuple(c) for c in lit] == [GREEN, (0, 0, 0), (0, 0, 0), GREEN]  # blink: 1 and 4
    saved = json.loads((tmp_path / "a" / "scenario.json").read_text())
    assert saved["programs"][0]["file"] == "program/programs-0/blink_forward.c"  # travels
    again = run(load_scenario(tmp_path / "a" / "scenario.json"), tmp_path / "b")
    assert again.summary["speed_m_s"] == result.summary["speed_m_s"]


@pytest.mark.parametrize(
    ("programs", "needle"),
    [
        ([{"file": str(BLINK), "modules": [5]}], "programs[0].modules: expected modules in 1..4"),
        ([{"file": str(BLINK), "modules": []}], "programs[0].modules: expected at least one"),
        (
            [{"file": str(BLINK), "modules": [1, 2]}, {"file": str(BLINK), "modules": [2]}],
            "programs[1].modules: module 2 already runs programs[0]",
        ),
        ([{"file": "", "modules": [1]}], "programs[0].file: expected the path"),
        ([{"file": str(BLINK), "modules": [1], "cflags": "-O2"}], "programs[0].cflags"),
        ([{"modules": [1], "colour": "red"}], "programs[0].colour: unknown key"),
        (
            [{"file": str(BLINK), "modules": [1], "cflags": ["-o/tmp/x.so"]}],
            "programs[0].cflags[0]: '-o/tmp/x.so' is not allowed",
        ),
    ],
)
def test_a_bad_programs_table_is_refused_naming_the_key(programs, needle):
    with pytest.raises(ParameterError) as err:
        _scenario(programs)
    assert any(needle in p for p in err.value.problems), err.value.problems


def test_a_program_that_does_not_build_names_its_table(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("#include <kilolib.h>\nvoid setup(void) { nope(); }\n")
    scenario = _scenario([{"file": str(bad), "modules": [2]}])
    with pytest.raises(ParameterError, match=r"programs\[0\]\.file"):
        run(scenario, tmp_path / "run")
    assert not (tmp_path / "run" / "trajectory.npz").exists()


def test_a_batch_checks_the_tables_programs_before_it_starts(tmp_path):
    """reproduce's check makes one module of the controller and builds each table's
    program once: a table for modules other than the first is built too."""
    from kilotwin.twin.trial import controller_build_problems

    assert controller_build_problems(_scenario([{"file": str(BLINK), "modules": [2, 3]}])) == []
    bad = tmp_path / "bad.c"
    bad.write_text("#include <kilolib.h>\nvoid setup(void) { nope(); }\n")
    problems = controller_build_problems(_scenario([{"file": str(bad), "modules": [3]}]))
    assert problems and problems[0].startswith("programs[0].file:")
