"""The FMU beyond FMPy: the shipped C host through FMI 2's C API with no Python tricks
(the FMU's binary loads its Python by itself), the recorded environment, the version
check, variable bounds and the model named after its scenario."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from kilotwin import __version__
from kilotwin.cli import main
from kilotwin.twin.fmu.build import (
    PYTHONFMU_BINARY,
    export_fmu,
    libpython_path,
    loader_problems,
    model_identifier,
)
from kilotwin.twin.fmu.host import build_host, run_host
from kilotwin.twin.scenario import builtin

STEP_S, N_STEPS, SEED = 0.5, 3, 5
NAMES = ["com_x_m", "com_y_m", "heading_rad", "module[4].x_m"]
needs_loader = pytest.mark.skipif(
    bool(loader_problems()), reason=f"no self-loading FMU binary here: {loader_problems()}"
)


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    scenario = builtin("circle", 2, 2).replace(duration_s=4.0)
    return export_fmu(scenario, tmp_path_factory.mktemp("hosts") / "c22.fmu")


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The shipped C host (twin/fmu/c/fmi2_host.c), compiled with the system C compiler."""
    if loader_problems():
        pytest.skip(f"no self-loading FMU binary here: {loader_problems()}")
    return build_host()


def _config(unzipped: Path) -> dict:
    return json.loads((Path(unzipped) / "resources" / "kilotwin_fmu.json").read_text())


def _bare_env() -> dict:
    """What a plain non-Python host has: no Python variable, nothing preloaded, a system
    PATH (no Python of the exporter's on it)."""
    drop = ("PYTHON", "VIRTUAL_ENV", "LD_PRELOAD", "LD_LIBRARY_PATH")
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env["PATH"] = "/usr/bin:/bin"
    return env


def _run_host(host, unzipped, md, names):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [
        str(host),
        str(unzipped),
        md.coSimulation.modelIdentifier,
        md.guid,
        str(STEP_S),
        str(N_STEPS),
        str(SEED),
        str(vr["seed"]),
        *(str(vr[n]) for n in names),
    ]
    return subprocess.run(
        args,
        env=_bare_env(),
        capture_output=True,
        text=True,
        cwd=Path(unzipped).parent,
        timeout=600,
    )


def _fmpy_reference(fmu, names=NAMES):
    return simulate_fmu(
        str(fmu),
        stop_time=N_STEPS * STEP_S,
        output_interval=STEP_S,
        start_values={"seed": SEED},
        output=names,
    )


@needs_loader
def test_a_plain_c_host_runs_the_fmu_without_ld_preload_and_gets_fmpys_numbers(fmu, host):
    """dlopen + fmi2Instantiate..fmi2DoStep from C, in a process with no Python variable,
    no LD_PRELOAD and a system PATH: the FMU's binary loads the exporting Python itself,
    which finds kilotwin through its own environment; the host calls nothing of
    PythonFMU's and exits cleanly (Python finalised at exit by the FMU's binary)."""
    done = run_host(fmu, STEP_S, N_STEPS, SEED, NAMES, env=_bare_env())
    assert done.returncode == 0, done.stderr[-2000:]
    rows = np.array(done.rows)
    ref = _fmpy_reference(fmu)
    assert rows.shape == (N_STEPS + 1, 1 + len(NAMES))
    np.testing.assert_array_equal(rows[:, 0], ref["time"])
    for j, name in enumerate(NAMES):
        np.testing.assert_array_equal(rows[:, 1 + j], ref[name])
    assert rows[-1, 2] != rows[0, 2]  # the robot moved: the steps did something
    with zipfile.ZipFile(fmu) as z:  # PythonFMU's binary beside the FMU's own
        assert f"binaries/linux64/{PYTHONFMU_BINARY}" in z.namelist()


@needs_loader
def test_kilotwin_fmu_host_prints_the_same_numbers(fmu, capsys):
    argv = ["fmu-host", str(fmu), "--step", str(STEP_S), "--steps", str(N_STEPS)]
    assert main([*argv, "--seed", str(SEED), "--output", "com_x_m", "--output", "com_y_m"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "time_s com_x_m com_y_m"
    rows = np.array([[float(x) for x in line.split()] for line in lines[1:]])
    ref = _fmpy_reference(fmu, ["com_x_m", "com_y_m"])
    np.testing.assert_array_equal(rows[:, 1], ref["com_x_m"])
    np.testing.assert_array_equal(rows[:, 2], ref["com_y_m"])


def test_kilotwin_fmu_host_names_a_wrong_output(fmu, capsys):
    assert main(["fmu-host", str(fmu), "--output", "com_x"]) == 2
    err = capsys.readouterr().err
    assert "--output com_x: the FMU has no such variable" in err and "com_x_m" in err
    assert main(["fmu-host", str(fmu), "--output", "success"]) == 2
    assert "not a Real" in capsys.readouterr().err


def test_a_c_host_gets_the_version_mismatch_in_words(fmu, host, tmp_path):
    md = read_model_description(str(fmu))
    unzipped = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    config_file = unzipped / "resources" / "kilotwin_fmu.json"
    config = json.loads(config_file.read_text())
    config["kilotwin"] = "0.0.0+elsewhere"
    config_file.write_text(json.dumps(config))
    done = _run_host(host, unzipped, md, ["com_x_m"])
    assert done.returncode == 1
    assert "exported with kilotwin 0.0.0+elsewhere" in done.stderr
    assert f"has kilotwin {__version__}" in done.stderr
    assert "fmi2Instantiate failed" in done.stderr


def test_fmpy_refuses_an_fmu_from_another_kilotwin_version(fmu, tmp_path):
    bad = tmp_path / "other_version.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "resources/kilotwin_fmu.json":
                config = json.loads(data)
                config["kilotwin"] = "9.9.9"
                data = json.dumps(config).encode()
            dst.writestr(info, data)
    messages = []

    def logger(env, instance, status, category, message):
        messages.append(message.decode())

    with pytest.raises(Exception, match="nstantiate"):
        simulate_fmu(
            str(bad), stop_time=1.0, output_interval=0.5, logger=logger, debug_logging=True
        )
    text = "\n".join(messages)
    assert "exported with kilotwin 9.9.9" in text and "export the FMU again" in text


def test_the_export_records_where_kilotwin_is_installed(fmu, tmp_path):
    env = _config(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))["environment"]
    assert env["executable"] == sys.executable
    assert env["libpython"] == libpython_path()
    # the folder pip installed kilotwin into (its .pth files hold the editable finder)
    assert any(list(Path(d).glob("kilotwin-*.dist-info")) for d in env["site_dirs"])


def test_variables_have_the_bounds_the_twin_checks(fmu):
    md = read_model_description(str(fmu))
    by_name = {v.name: v for v in md.modelVariables}

    def bounds(name):
        v = by_name[name]
        return (None if v.min is None else float(v.min), None if v.max is None else float(v.max))

    assert bounds("seed") == (0, 2**31 - 1)
    assert bounds("target") == (0, 2)
    assert bounds("module[1].left_duty_override") == (-1, 255)
    assert bounds("ir_loss_prob") == (0.0, 1.0)
    assert bounds("stiffness_n_per_m") == (0.0, None)
    assert bounds("alpha_deg") == (0.0, 90.0)
    assert bounds("reset_period_ticks") == (1, None)
    assert bounds("heading_rad") == (-np.pi, np.pi)
    assert bounds("com_x_m") == (None, None)  # no bound: modules may leave the arena
    assert validate_fmu(str(fmu)) == []  # every start value inside its bounds


def test_the_fmu_is_named_after_its_scenario(fmu):
    md = read_model_description(str(fmu))
    assert md.modelName == md.coSimulation.modelIdentifier == "kilotwin_circle_2x2_planar_rule"
    with zipfile.ZipFile(fmu) as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/")]
    assert "binaries/linux64/kilotwin_circle_2x2_planar_rule.so" in binaries
    own = [n for n in binaries if not n.endswith(f"/{PYTHONFMU_BINARY}")]  # loaded by it
    assert own and all("/kilotwin_circle_2x2_planar_rule." in n for n in own)


def test_model_identifiers_are_c_names():
    sc = builtin("straight", 3, 2).replace(controller="rule-leaderless")
    assert model_identifier(sc) == "kilotwin_straight_3x2_planar_rule_leaderless"


def test_export_fmu_names_the_file_after_the_scenario_by_default(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["export-fmu", "--scenario", "straight", "--size", "2x2"]) == 0
    assert (tmp_path / "kilotwin_straight_2x2_planar_rule.fmu").is_file()
    assert "kilotwin_straight_2x2_planar_rule.fmu" in capsys.readouterr().out


def test_without_a_compiler_the_fmu_keeps_pythonfmus_binary_and_says_why(tmp_path, monkeypatch):
    import kilotwin.twin.fmu.build as build

    monkeypatch.setattr(build, "loader_problems", lambda: ["no C compiler (cc, or $CC)"])
    notes = []
    path = export_fmu(builtin("straight", 1, 1).replace(duration_s=1.0), tmp_path / "s.fmu", notes)
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert f"binaries/linux64/{PYTHONFMU_BINARY}" not in names
    assert "binaries/linux64/kilotwin_straight_1x1_planar_rule.so" in names
    assert len(notes) == 1 and "no C compiler" in notes[0] and "preload" in notes[0]
    assert validate_fmu(str(path)) == []


def test_fmpy_in_another_virtual_environment_runs_the_fmu(fmu, tmp_path):
    """A Python host of the same Python but another venv (its own site-packages empty,
    no Python variable): the FMU imports the exporter's kilotwin, same numbers."""
    venv = tmp_path / "other"
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run(
        [base, "-m", "venv", "--without-pip", "--system-site-packages", str(venv)], check=True
    )
    code = (
        "import json, sys\n"
        "from fmpy import simulate_fmu\n"
        f"r = simulate_fmu({str(fmu)!r}, stop_time={N_STEPS * STEP_S}, output_interval={STEP_S},"
        f" start_values={{'seed': {SEED}}}, output=['com_x_m'])\n"
        "print(json.dumps([sys.prefix, [float(x) for x in r['com_x_m']]]))\n"
    )
    done = subprocess.run(
        [str(venv / "bin" / "python"), "-c", code],
        env=_bare_env(),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    if done.returncode != 0 and "No module named 'fmpy'" in done.stderr:
        pytest.skip("fmpy is not in the base Python's site-packages")
    assert done.returncode == 0, done.stderr[-2000:]
    prefix, com_x = json.loads(done.stdout.strip().splitlines()[-1])
    assert prefix == str(venv)  # the host is the other environment's Python
    assert com_x == list(_fmpy_reference(fmu, ["com_x_m"])["com_x_m"])
