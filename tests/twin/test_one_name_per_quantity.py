"""A lattice spring's quantities have one name each, from scenario key to model field to
FMU variable (issue 27 item 4)."""

import dataclasses

from kilotwin.models.kilobot import KilobotParams, SpringParams
from kilotwin.twin.fmu.variables import parameters
from kilotwin.twin.scenario import LatticeConfig, builtin
from kilotwin.twin.scenario_schema import scenario_schema
from kilotwin.twin.trial import module_params

SPRING = {f.name for f in dataclasses.fields(SpringParams)}


def test_the_scenario_keys_the_schema_and_the_model_field_share_the_springs_names():
    lattice = {f.name for f in dataclasses.fields(LatticeConfig)}
    assert SPRING <= lattice
    schema = scenario_schema()["$defs"]["LatticeConfig"]["properties"]
    assert SPRING <= set(schema)
    for name in SPRING:  # the same defaults, from the model's one set
        assert schema[name]["default"] == getattr(SpringParams(), name)
    assert KilobotParams().spring == SpringParams()


def test_the_fmus_spring_parameters_are_named_as_the_scenario_keys():
    names = {v.name for v in parameters(builtin("circle", 2, 2))}
    spring_like = {n for n in names if n.endswith(("_n_per_m", "_n_s_per_m", "length_m"))}
    assert spring_like and spring_like <= SPRING


def test_a_scenarios_springs_reach_the_model_unchanged():
    lattice = LatticeConfig(2, 2, stiffness_n_per_m=1.7, damping_n_s_per_m=0.02, rest_length_m=0.04)
    scenario = builtin("straight", 2, 2).replace(lattice=lattice)
    assert module_params(scenario).spring == SpringParams(1.7, 0.02, 0.04) == lattice.spring
