"""A user's own controller: from a file, a module or an installed plugin, in every command;
re-registering from a re-run cell; Dask workers importing it by name."""

import json
import re
import sys
import textwrap
from pathlib import Path

import pytest

from kilotwin.cli import main
from kilotwin.controllers import base
from kilotwin.controllers.base import ControllerInfo, get_controller, register
from kilotwin.experiments.reproduce import results

DOC = Path(__file__).parents[2] / "docs" / "controllers.md"


def _pulse_source() -> str:
    """The worked example of docs/controllers.md (the python block after 'pulse.py')."""
    text = DOC.read_text()
    start = text.index("A worked example, `pulse.py`")
    return re.search(r"```python\n(.*?)```", text[start:], re.S)[1]


@pytest.fixture
def pulse_file(tmp_path):
    path = tmp_path / "pulse.py"
    path.write_text(_pulse_source())
    yield path
    base._REGISTRY.pop("pulse", None)
    base._IMPORTED.clear()


def _speed(out: Path) -> float:
    return json.loads((out / "summary.json").read_text())["speed_m_s"]


def test_the_documented_controller_runs_from_its_file_at_about_half_the_open_loop_speed(
    pulse_file, tmp_path
):
    spec = f"{pulse_file}:Pulse"
    common = ["run", "straight", "--size", "2x2", "--duration", "16", "--quiet"]
    assert main([*common, "--controller", spec, "--out", str(tmp_path / "p")]) == 0
    assert main([*common, "--controller", "open-loop", "--out", str(tmp_path / "o")]) == 0
    saved = json.loads((tmp_path / "p" / "scenario.json").read_text())
    assert saved["controller"] == "controller/pulse.py:Pulse"  # the spec of its copy
    ratio = _speed(tmp_path / "p") / _speed(tmp_path / "o")
    assert 0.3 < ratio < 0.6, ratio
    assert "pulse" in base.registered_names()  # its @register ran when the file loaded


def test_reproduce_on_a_dask_worker_imports_the_file_by_name_and_matches_in_process(
    pulse_file, tmp_path
):
    outs = {}
    for workers in ("0", "1"):
        outs[workers] = tmp_path / f"w{workers}"
        argv = ["reproduce", "straight", "--controller", f"{pulse_file}:Pulse", "--sizes", "2"]
        argv += ["--trials", "1", "--duration", "6", "--quiet", "--workers", workers]
        assert main([*argv, "--out", str(outs[workers])]) == 0
    rows = {w: results.read_table(o / results.TABLE) for w, o in outs.items()}
    assert rows["0"][0]["controller"] == f"{pulse_file}:Pulse"
    assert rows["0"][0]["speed_m_s"] > 0
    assert rows["1"][0]["speed_m_s"] == rows["0"][0]["speed_m_s"]  # same seed, same bits


def test_a_module_spec_and_an_entry_point_name_the_same_class(tmp_path, monkeypatch):
    package = tmp_path / "mypulse"
    package.mkdir()
    (package / "__init__.py").write_text(_pulse_source().replace('@register("pulse")', ""))
    dist = tmp_path / "mypulse-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mypulse\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[kilotwin.controllers]\nmy-pulse = mypulse:Pulse\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        assert "my-pulse" in base.registered_names()  # listed before it is imported
        by_module = get_controller("mypulse:Pulse")
        by_plugin = get_controller("my-pulse")
        assert by_plugin.factory is by_module.factory
        assert by_plugin.info == ControllerInfo()  # a bare class gets the defaults
        argv = ["run", "straight", "--size", "2x2", "--duration", "2", "--quiet"]
        assert main([*argv, "--controller", "my-pulse", "--out", str(tmp_path / "r")]) == 0
    finally:
        base._REGISTRY.pop("my-pulse", None)
        base._IMPORTED.pop("mypulse:Pulse", None)
        sys.modules.pop("mypulse", None)


def test_a_rerun_notebook_cell_replaces_its_controller_but_another_class_raises():
    cell = textwrap.dedent(
        """
        @register("notebook-ctrl", ControllerInfo(ark_bit_to_all=VALUE))
        class Mine:
            pass
        """
    )
    try:
        for value in (False, True):  # the cell run twice, edited in between
            exec(
                cell.replace("VALUE", str(value)),
                {"register": register, "ControllerInfo": ControllerInfo, "__name__": "__main__"},
            )
        assert get_controller("notebook-ctrl").info.ark_bit_to_all is True

        class Other:
            pass

        with pytest.raises(ValueError, match="registered twice"):
            register("notebook-ctrl")(Other)
    finally:
        base._REGISTRY.pop("notebook-ctrl", None)


@pytest.mark.parametrize(
    "spec,needle",
    [
        ("no/such/file.py:Pulse", "no such file 'no/such/file.py'"),
        ("no_such_module_xyz:Pulse", "cannot import module 'no_such_module_xyz'"),
        ("PULSE:Pulse", "cannot import module"),
        ("kilotwin.controllers.open_loop:OpenLop", "did you mean 'OpenLoop'"),
        ("kilotwin.controllers.open_loop:", "expected package.module:ClassName"),
    ],
)
def test_bad_specs_fail_before_simulating_naming_the_field(spec, needle, capsys):
    assert main(["run", "straight", "--controller", spec, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "controller:" in err and needle in err


def test_a_file_that_raises_on_import_is_reported(tmp_path, capsys):
    bad = tmp_path / "bad.py"
    bad.write_text("raise RuntimeError('broken on purpose')\n")
    assert main(["run", "straight", "--controller", f"{bad}:X", "--quiet"]) == 2
    assert "RuntimeError: broken on purpose" in capsys.readouterr().err


def test_tune_and_export_fmu_accept_a_file_controller(pulse_file, tmp_path, capsys):
    # tune refuses a controller without RuleParams, naming it, before any trial runs
    argv = ["tune", "--scenario", "straight", "--controller", f"{pulse_file}:Pulse"]
    assert main([*argv, "--workers", "0", "--out", str(tmp_path / "t")]) == 2
    assert "does not take RuleParams" in capsys.readouterr().err
    import zipfile

    fmu = tmp_path / "pulse.fmu"
    argv = ["export-fmu", "--scenario", "straight", "--size", "2x2"]
    main([*argv, "--controller", f"{pulse_file}:Pulse", "--out", str(fmu)])
    with zipfile.ZipFile(fmu) as z:
        name = next(n for n in z.namelist() if n.endswith(".json") and "resources" in n)
        scenario = json.loads(z.read(name))["scenario"]
    assert scenario["controller"] == f"{pulse_file.resolve()}:Pulse"
    assert base.absolute_spec("pulse.py:Pulse") == f"{Path('pulse.py').resolve()}:Pulse"
    assert base.absolute_spec("mypkg.mod:Cls") == "mypkg.mod:Cls"


def _doc_block(header: str) -> str:
    """The fenced block of docs/controllers.md whose first line is ``header``."""
    blocks = re.findall(r"```(?:toml|sh)\n(.*?)```", DOC.read_text(), re.S)
    return next(b for b in blocks if b.startswith(header))


def test_the_documented_parameters_reach_the_constructor_from_a_scenario_and_a_file(
    pulse_file, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pulse.toml").write_text(_doc_block("# pulse.toml"))
    (tmp_path / "pulse-params.toml").write_text(_doc_block("# pulse-params.toml"))
    command = _doc_block("kilotwin run pulse.toml").split()
    assert command[:2] == ["kilotwin", "run"]
    argv = command[1:] + ["--quiet", "--out", "p"]
    argv[argv.index("--duration") + 1] = "16"
    assert main(argv) == 0
    ran = json.loads((tmp_path / "p" / "summary.json").read_text())["controller_params"]
    assert ran == {"drive_s": 3.0, "pause_s": 1.0}  # the scenario's, then the file's on top
    common = ["run", "straight", "--size", "2x2", "--duration", "16", "--quiet"]
    assert main([*common, "--controller", "open-loop", "--out", "o"]) == 0
    ratio = _speed(tmp_path / "p") / _speed(tmp_path / "o")
    assert 0.55 < ratio < 0.9, ratio  # three quarters of each 4 s period driving


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ("drive = 3.0", "takes drive_s, pause_s, got 'drive' (did you mean 'drive_s'?)"),
        ('drive_s = "fast"', "drive_s: expected float like the default 2.0, got 'fast'"),
    ],
)
def test_a_bad_keyword_is_refused_before_anything_runs(
    pulse_file, tmp_path, capsys, params, message
):
    for where, option in (("controller_params", None), ("params_file", "--params")):
        out = tmp_path / f"r-{where}"
        scenario = tmp_path / "pulse.toml"
        table = f"controller_params = {{ {params} }}\n" if option is None else ""
        scenario.write_text(f'base = "straight"\ncontroller = "{pulse_file}:Pulse"\n{table}')
        argv = ["run", str(scenario), "--size", "2x2"]
        if option is not None:
            path = tmp_path / "bad.toml"
            path.write_text(params + "\n")
            argv += [option, str(path)]
        assert main([*argv, "--quiet", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err, err
        assert where in err
        assert not out.exists()
