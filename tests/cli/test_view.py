"""`kilotwin view`: its place in --help, and bad input refused before anything is served."""

from pathlib import Path

import pytest

from kilotwin.cli import main

PROGRAM = Path(__file__).parents[2] / "examples" / "kilobot" / "blink_forward.c"


def test_help_lists_view(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "\n    view" in capsys.readouterr().out


def test_view_of_a_folder_that_is_no_run_names_what_is_missing(tmp_path, capsys):
    assert main(["view", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "has no model.xml, trajectory.npz, scenario.json" in err


def test_view_of_a_record_refuses_scenario_options(tmp_path, capsys):
    assert main(["view", str(tmp_path), "--size", "3x3", "--seed", "2"]) == 2
    assert "--size, --seed cannot change a recorded run" in capsys.readouterr().err


def test_view_of_an_unknown_scenario_suggests_one(capsys):
    assert main(["view", "circel"]) == 2
    assert "did you mean 'circle'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["view", "circle", "--speedup", "0"], "argument --speedup"),
        (["view", "circle", "--port", "-1"], "argument --port"),
        (["view", "circle", "--size", "1x3"], "argument --size"),
    ],
)
def test_bad_view_options_name_the_option(argv, needle, capsys):
    with pytest.raises(SystemExit) as err:
        main(argv)
    assert err.value.code == 2 and needle in capsys.readouterr().err


def test_a_port_in_use_is_refused_before_the_trial_is_built(capsys):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["view", "circle", "--size", "2x2", "--port", str(port)]) == 2
    assert f"--port {port} is in use" in capsys.readouterr().err


def test_view_takes_a_c_program_and_serves_its_trial_with_the_programs_legend(monkeypatch):
    from kilotwin.twin.view import studio

    served = []
    monkeypatch.setattr(studio, "serve", lambda source, **kw: served.append(source))
    program = str(PROGRAM)
    assert main(["view", "straight", "--size", "2x2", "--program", program]) == 0
    (source,) = served
    assert source.scenario.controller == "program"
    assert source.scenario.controller_params["program"] == program
    assert source.time_s == 0.0  # nothing stepped before a browser connects
    assert source.legend[0][1].startswith("LED as set by the program")


def test_view_of_a_record_refuses_a_program(tmp_path, capsys):
    assert main(["view", str(tmp_path), "--program", str(PROGRAM)]) == 2
    assert "--program cannot change a recorded run" in capsys.readouterr().err
