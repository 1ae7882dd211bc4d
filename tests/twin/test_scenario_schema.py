"""The scenario reference generated from the dataclasses, JSON round trips and ``base``."""

import json
from pathlib import Path

import numpy as np
import pytest

from kilotwin.cli import main
from kilotwin.models.checks import ParameterError
from kilotwin.models.pace import paced_drive
from kilotwin.twin.scenario import BUILTIN, builtin, load_scenario, set_key
from kilotwin.twin.scenario_schema import scenario_markdown, scenario_schema

DOC = Path(__file__).parents[2] / "docs" / "scenario.md"


def test_the_committed_reference_is_the_generated_one():
    assert DOC.read_text() == scenario_markdown(), (
        "regenerate: kilotwin scenario --markdown > docs/scenario.md"
    )


def test_the_schema_accepts_every_builtin_and_refuses_unknown_keys_and_wrong_types(capsys):
    jsonschema = pytest.importorskip("jsonschema")
    assert main(["scenario", "--schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema == json.loads(json.dumps(scenario_schema()))
    validator = jsonschema.Draft202012Validator(schema)
    for name in BUILTIN:
        validator.validate(builtin(name).to_mapping())
    validator.validate({"base": "circle", "lattice": {"rows": 4}})
    for bad in (
        {"lattice": {"rowz": 3}},
        {"fidelity": "vibrato"},
        {"start": {"com_xy_m": [1.0]}},
        {"duration_s": "long"},
        {"base": "square"},
    ):
        assert not validator.is_valid(bad), bad
    props = schema["$defs"]["LatticeConfig"]["properties"]
    assert props["stiffness_n_per_m"]["default"] == 0.6 and "spring" in props["links"]["enum"]


def test_the_scenario_json_that_run_writes_runs_again_to_the_same_trajectory(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    argv = ["run", "circle", "--size", "2x2", "--duration", "4", "--seed", "3", "--quiet"]
    assert main([*argv, "--out", str(first)]) == 0
    saved = first / "scenario.json"
    assert main(["run", str(saved), "--quiet", "--out", str(second)]) == 0
    assert load_scenario(saved) == load_scenario(second / "scenario.json")
    ran = builtin("circle", 2, 2).replace(seed=3, duration_s=4.0)
    # the record names the drive that ran (the level's fit at the pace), so it travels
    assert load_scenario(saved) == ran.replace(drive=paced_drive(ran.fidelity, ran.pace))
    with np.load(first / "trajectory.npz") as a, np.load(second / "trajectory.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            assert np.array_equal(a[key], b[key]), key


def test_base_starts_from_a_builtin_sized_by_the_file_and_changes_only_its_keys(tmp_path):
    path = tmp_path / "soft.toml"
    path.write_text(
        'base = "circle"\nname = "circle-soft"\nduration_s = 300\n\n'
        "[lattice]\nrows = 4\ncols = 4\nstiffness_n_per_m = 0.2\n"
    )
    scenario = load_scenario(path)
    circle = builtin("circle", 4, 4)
    assert scenario.lattice.stiffness_n_per_m == 0.2 and scenario.duration_s == 300.0
    assert scenario == set_key(
        circle.replace(name="circle-soft", duration_s=300.0), "lattice.stiffness_n_per_m", 0.2
    )
    assert scenario.overhead == circle.overhead and scenario.success == circle.success
    path.write_text('base = "circel"\nseed = -1\n')
    with pytest.raises(ParameterError) as err:
        load_scenario(path)
    assert any("base: unknown built-in 'circel'" in p and "circle" in p for p in err.value.problems)
    assert any(p.startswith("seed:") for p in err.value.problems)  # all at once


def test_set_key_names_a_wrong_path():
    with pytest.raises(ParameterError, match="lattice has no key 'stifness_n_per_m'.*stiffness"):
        set_key(builtin("straight"), "lattice.stifness_n_per_m", 0.2)
    with pytest.raises(ParameterError, match="lattice.stiffness_n_per_m"):
        set_key(builtin("straight"), "lattice.stiffness_n_per_m", "soft")
