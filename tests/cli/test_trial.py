"""The command line: outputs of `run`, and bad options named as the user wrote them."""

import io
import json
import sys

import pytest

from kilotwin.cli import main


def _run_open_loop(out, duration_s: float, *extra: str) -> int:
    """``kilotwin run straight`` for a 2 x 2 open-loop robot, quietly, into ``out``."""
    argv = ["run", "straight", "--size", "2x2", "--controller", "open-loop"]
    return main([*argv, "--duration", f"{duration_s:g}", *extra, "--out", str(out), "--quiet"])


def test_run_writes_every_output(tmp_path, capsys):
    code = _run_open_loop(tmp_path, 3, "--seed", "2")
    assert code == 0
    for name in ("summary.json", "trajectory.npz", "trajectory.png", "scenario.json", "model.xml"):
        assert (tmp_path / name).exists(), name
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seed"] == 2 and summary["n_modules"] == 4 and summary["fidelity"] == "planar"
    assert "timeout" in capsys.readouterr().out


def test_run_without_the_figure_writes_the_rest_and_imports_no_matplotlib(tmp_path):
    import subprocess

    probe = (
        "import sys; from kilotwin.cli import main; code = main(sys.argv[1:]); "
        "print(code, 'matplotlib' in sys.modules)"
    )
    argv = ["run", "straight", "--size", "2x2", "--duration", "1", "--quiet", "--no-figure"]
    out = subprocess.run(
        [sys.executable, "-c", probe, *argv, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    assert out[-1] == "0 False"
    assert out[-2] == f"wrote {tmp_path}/summary.json, trajectory.npz, scenario.json, model.xml"
    for name in ("summary.json", "trajectory.npz", "scenario.json", "model.xml"):
        assert (tmp_path / name).exists(), name
    assert not (tmp_path / "trajectory.png").exists()


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["run", "straight", "--size", "1x4"], "argument --size"),
        (["run", "straight", "--size", "three"], "argument --size"),
        (["run", "straight", "--duration", "-5"], "argument --duration"),
        (["run", "straight", "--duration", "nan"], "argument --duration"),
        (["run", "straight", "--fidelity", "vibrato"], "argument --fidelity"),
        (["run", "straight", "--params", "/no/such/file.toml"], "argument --params"),
        (["calibrate", "--trials", "0"], "argument --trials"),
    ],
)
def test_bad_options_fail_before_simulating_and_name_the_option(argv, needle, capsys):
    with pytest.raises(SystemExit) as err:
        main(argv)
    assert err.value.code == 2
    assert needle in capsys.readouterr().err


def test_unknown_controller_is_reported_with_a_suggestion(capsys):
    assert main(["run", "straight", "--controller", "rulle", "--quiet"]) == 2
    assert "did you mean 'rule'" in capsys.readouterr().err


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for command in ("run", "calibrate", "render", "analyze", "reproduce", "export-fmu", "tune"):
        assert f"\n    {command}" in out, command


def test_render_rejects_a_folder_without_a_run(tmp_path, capsys):
    assert main(["render", str(tmp_path), "--out", str(tmp_path / "x.mp4")]) == 2
    assert "has no model.xml" in capsys.readouterr().err


def test_render_writes_an_mp4(tmp_path):
    run_dir = tmp_path / "run"
    assert _run_open_loop(run_dir, 4) == 0
    out = tmp_path / "trial.mp4"
    # a fresh process: MUJOCO_GL must be chosen before MuJoCo is imported
    import subprocess
    import sys

    cmd = [
        sys.executable,
        "-m",
        "kilotwin",
        "render",
        str(run_dir),
        "--out",
        str(out),
        "--speedup",
        "4",
        "--fps",
        "5",
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    assert out.stat().st_size > 1000


def test_run_with_a_params_file_runs_that_parameter_set(tmp_path, capsys):
    """--params reaches the rule controller: the run equals run() with those fields."""
    import numpy as np

    from kilotwin.controllers.rule_params import RuleParams
    from kilotwin.twin.run import run
    from kilotwin.twin.scenario import builtin

    params = RuleParams(blue_diagonal_low_cm=9.6, angle_low_deg=80.0)
    path = params.to_file(tmp_path / "p.toml")
    out = tmp_path / "run"
    argv = ["run", "straight", "--size", "2x2", "--duration", "20", "--params", str(path)]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "scenario.json").read_text())["params_file"] == "params.toml"
    assert (out / "params.toml").read_text() == path.read_text()  # the copy beside it
    written = np.load(out / "trajectory.npz")
    base = builtin("straight", 2, 2).replace(duration_s=20.0)
    direct = run(base.replace(controller_params=params.as_dict()).validate()).trajectory
    published = run(base.validate()).trajectory
    for key in ("t_s", "x_m", "y_m", "heading_rad"):
        np.testing.assert_array_equal(written[key], direct[key])
    assert not np.array_equal(written["x_m"], published["x_m"])
    assert "timeout" in capsys.readouterr().out


def test_calibrate_writes_the_planar_calibration(tmp_path, capsys):
    """One planar trial: forward speed and pivot rate of the fitted drive (drive_fit.json)
    at the default arena pace, and one noisy 1 x 1 straight trial counted."""
    import math

    from kilotwin.models.calibration import ModuleSetup
    from kilotwin.models.noise import NoiseParams

    argv = ["calibrate", "--fidelity", "planar", "--trials", "1", "--straight-trials", "1"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "calibration.json").read_text())
    fitted = ModuleSetup("planar", pace="arena").drive_params()  # 0.6 cm/s
    assert summary["fidelity"] == "planar" and summary["trials"] == 1
    assert summary["pace"] == "arena" and summary["floor_friction"] == 0.40
    assert summary["forward_speed_m_s"]["mean"] == pytest.approx(fitted.forward_speed_m_s, rel=1e-3)
    turn = math.degrees(fitted.pivot_rate_rad_s)  # 28.08 deg/s
    assert summary["turn_rate_deg_s"]["mean"] == pytest.approx(turn, rel=1e-3)
    assert summary["turn_rate_left_deg_s"] == summary["turn_rate_right_deg_s"]  # symmetric
    assert summary["straight_trials"] == 1 and summary["straight_success_rate"] in (0.0, 1.0)
    assert summary["noise"] == NoiseParams().__dict__
    out = capsys.readouterr().out
    printed_cm_s = float(out.split("forward ")[1].split(" cm/s")[0])
    assert printed_cm_s == pytest.approx(100 * fitted.forward_speed_m_s, abs=0.0011)
    assert "wrote" in out


def test_render_rejects_a_run_folder_without_its_scenario(tmp_path, capsys):
    """render draws the scenario's path and finish line: a run without scenario.json is refused."""
    run_dir = tmp_path / "run"
    assert _run_open_loop(run_dir, 1) == 0
    (run_dir / "scenario.json").unlink()
    assert main(["render", str(run_dir), "--out", str(tmp_path / "x.mp4")]) == 2
    assert "has no scenario.json" in capsys.readouterr().err


@pytest.mark.parametrize(
    "terminal, quiet, bar", [(True, False, True), (False, False, False), (True, True, False)]
)
def test_run_shows_a_bar_over_simulated_seconds_on_a_terminal_only(
    terminal, quiet, bar, tmp_path, monkeypatch, capsys
):
    class Stream(io.StringIO):
        def isatty(self) -> bool:
            return terminal

    stderr = Stream()
    monkeypatch.setattr(sys, "stderr", stderr)
    argv = ["run", "straight", "--size", "1x1", "--duration", "4", "--out", str(tmp_path)]
    assert main([*argv, *(["--quiet"] if quiet else [])]) == 0
    text = stderr.getvalue().replace("\r", "\n")
    if bar:
        last = text.strip().splitlines()[-1]
        assert last.startswith("straight 1x1") and "4/4" in last and "s/s" in last
    else:
        assert text == ""
    assert "timeout: time limit 4 s reached" in capsys.readouterr().out
