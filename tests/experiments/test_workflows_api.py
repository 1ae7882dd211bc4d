"""Issue 27.3: ``kilotwin.experiments`` exposes the four workflows to Python users, loaded
on first use (no Dask, Optuna or CasADi at import), and the names stay the functions
after their subpackages are imported."""

import json
import subprocess
import sys

import pytest

HEAVY = ("dask", "distributed", "optuna", "casadi", "pyarrow")


def _child(code: str) -> list:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_workflows_loads_no_heavy_package():
    code = (
        "import json, sys, inspect\n"
        "from kilotwin.experiments import (compare_levels, reproduce, reproduce_settings,\n"
        "    sensitivity, tune, TuneSettings, SensitivitySettings, CompareConfig)\n"
        "kinds = [inspect.isfunction(f) for f in (reproduce, tune, sensitivity, compare_levels)]\n"
        f"print(json.dumps([kinds, [m for m in {HEAVY!r} if m in sys.modules]]))\n"
    )
    assert _child(code) == [[True] * 4, []]


def test_the_names_stay_the_workflows_after_the_subpackages_are_imported():
    import kilotwin.experiments as ex
    from kilotwin.experiments import compare_levels, reproduce, sensitivity
    from kilotwin.experiments.compare_levels import CompareConfig  # the module, by name
    from kilotwin.experiments.reproduce import runner
    from kilotwin.experiments.reproduce.workflow import reproduce as defined
    from kilotwin.experiments.sensitivity import study

    assert reproduce is defined and ex.reproduce is defined
    assert callable(sensitivity) and sensitivity.__module__.endswith("sensitivity.workflow")
    assert compare_levels.__name__ == "compare_levels" and callable(compare_levels)
    assert runner.__name__ == "kilotwin.experiments.reproduce.runner"
    assert study.SensitivitySettings is ex.SensitivitySettings
    assert CompareConfig is ex.CompareConfig
    assert sys.modules["kilotwin.experiments.reproduce"].__name__.endswith("reproduce")


def test_an_unknown_name_is_an_attribute_error():
    import kilotwin.experiments as ex

    with pytest.raises(AttributeError, match="no attribute 'reproduse'"):
        ex.reproduse  # noqa: B018
    assert {"reproduce", "tune", "sensitivity", "compare_levels"} <= set(dir(ex))


def test_bad_settings_raise_one_error_before_anything_is_written(tmp_path):
    from kilotwin.experiments import TuneSettings, reproduce, reproduce_settings, tune
    from kilotwin.models.checks import ParameterError

    with pytest.raises(ParameterError, match="base_seed"):
        reproduce(reproduce_settings("straight", seed=-1), tmp_path / "r", sizes=[(1, 1)])
    with pytest.raises(ParameterError, match="trials") as err:
        tune(TuneSettings(trials=0, seeds_per_trial=0), tmp_path / "t")
    assert len(err.value.problems) == 2
    with pytest.raises(ParameterError, match="neither a protocol"):
        reproduce_settings("straigt")
    assert not any(tmp_path.iterdir())


def test_ctrl_c_raises_interrupted_saying_what_was_kept(tmp_path, monkeypatch):
    from kilotwin.experiments import (
        Interrupted,
        SensitivitySettings,
        reproduce,
        reproduce_settings,
        sensitivity,
    )
    from kilotwin.experiments.reproduce import runner
    from kilotwin.experiments.sensitivity import study

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "reproduce", ctrl_c)
    monkeypatch.setattr(study, "run_study", ctrl_c)
    with pytest.raises(Interrupted) as err:
        reproduce(reproduce_settings("straight"), tmp_path / "r", sizes=[(1, 1)], trials=1)
    assert err.value.kept == f"0 trials recorded in {tmp_path / 'r'}"
    assert isinstance(err.value, KeyboardInterrupt)  # a notebook's Ctrl-C, as before
    settings = SensitivitySettings(rows=1, cols=1, trials=1, parameters=("pair_bias",), combine=0)
    with pytest.raises(Interrupted, match="0 trials recorded"):
        sensitivity(settings, tmp_path / "s")
