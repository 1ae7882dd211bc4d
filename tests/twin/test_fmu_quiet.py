"""A host that drives some inputs of the FMU hears nothing from FMPy: the input table
holds every input, those it does not drive at their start values."""

import warnings

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from kilotwin.models.checks import ParameterError
from kilotwin.twin.fmu.build import export_fmu
from kilotwin.twin.fmu.inputs import input_signals
from kilotwin.twin.scenario import builtin

TIMES = [0.0, 1.0]
BITS = [1, 2]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    scenario = builtin("circle", 2, 2).replace(duration_s=2.0)
    return export_fmu(scenario, tmp_path_factory.mktemp("quiet") / "c22.fmu")


def _simulate(fmu, table, capfd):
    """simulate_fmu's outputs and everything it printed or warned."""
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate_fmu(
            str(fmu), stop_time=2.0, output_interval=0.5, input=table, output=["com_x_m"]
        )
    out, err = capfd.readouterr()
    return res["com_x_m"], out + err + "".join(str(w.message) for w in caught)


def test_the_full_input_table_is_quiet_and_runs_as_the_start_values_do(fmu, capfd):
    partial = np.array(
        list(zip(TIMES, BITS, strict=True)), dtype=[("time", float), ("target", np.int32)]
    )
    com_partial, said = _simulate(fmu, partial, capfd)
    assert said.count('missing input for variable "') == 9  # deform, 8 duty overrides
    table = input_signals(fmu, TIMES, {"target": BITS})
    com_full, said = _simulate(fmu, table, capfd)
    assert said == ""
    np.testing.assert_array_equal(com_full, com_partial)  # the unset inputs at their starts
    md = read_model_description(str(fmu))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert list(table.dtype.names) == ["time", *inputs]
    assert table["target"].tolist() == BITS and table["deform"].tolist() == [False, False]
    assert table["module[3].left_duty_override"].tolist() == [-1, -1]  # the firmware decides


def test_an_input_the_fmu_lacks_is_named_with_a_suggestion(fmu):
    with pytest.raises(ParameterError, match="'targett': the FMU has no such input.*'target'"):
        input_signals(fmu, TIMES, {"targett": BITS})
    with pytest.raises(ParameterError, match="expected 2 values"):
        input_signals(fmu, TIMES, {"target": [1]})
