"""A lean core: `run` loads none of the optional packages, and a command whose extra is
missing says which extra to install."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from kilotwin.cli import EXTRAS, main
from kilotwin.cli.install_hint import install_hint
from kilotwin.controllers import base

OPTIONAL = sorted(EXTRAS)


def test_a_rule_run_imports_no_optional_package(tmp_path):
    code = (
        "import json, sys\n"
        "from kilotwin.cli import main\n"
        f"assert main(['run', 'straight', '--size', '2x2', '--duration', '1', '--quiet', "
        f"'--out', {str(tmp_path)!r}]) == 0\n"
        f"print(json.dumps([m for m in {OPTIONAL!r} if m in sys.modules]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_every_optional_package_is_in_the_extra_the_message_names():
    project = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    core = " ".join(project["dependencies"]).replace("-", "_")
    for module, extra in EXTRAS.items():
        assert any(d.replace("-", "_").startswith(module) for d in extras[extra]), module
        assert module not in core, module


def test_tune_without_optuna_names_the_tune_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "optuna", None)
    argv = ["tune", "--scenario", "straight", "--trials", "1", "--workers", "0"]
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert install_hint("tune") in capsys.readouterr().err


def test_tune_runs_with_the_tune_extra_alone(tmp_path):
    """Issue 27: `tune` failed without CasADi (the analysis extra) for two constants and an
    isinstance; in a fresh process where casadi cannot be imported it runs a trial."""
    code = (
        "import json, sys\n"
        "sys.modules['casadi'] = None  # import casadi raises ImportError\n"
        "from kilotwin.cli import main\n"
        "argv = ['tune', '--scenario', 'straight', '--size', '2x2', '--trials', '1',\n"
        f"        '--duration', '2', '--workers', '0', '--quiet', '--out', {str(tmp_path)!r}]\n"
        "assert main(argv) == 0\n"
        "print(json.dumps('casadi' in sys.modules and sys.modules['casadi'] is not None))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) is False
    assert (tmp_path / "best_params.toml").is_file()


def test_an_mpc_controller_without_casadi_names_the_analysis_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "casadi", None)
    monkeypatch.delitem(sys.modules, "kilotwin.controllers.dmpc", raising=False)
    monkeypatch.delitem(base._REGISTRY, "dmpc", raising=False)
    assert main(["run", "straight", "--controller", "dmpc", "--quiet"]) == 2
    assert install_hint("analysis") in capsys.readouterr().err


def test_a_user_controller_importing_a_missing_package_is_reported(tmp_path, capsys):
    path = tmp_path / "needs_torch.py"
    path.write_text("import no_such_package_xyz\n")
    assert main(["run", "straight", "--controller", f"{path}:X", "--quiet"]) == 2
    assert "No module named 'no_such_package_xyz'" in capsys.readouterr().err


@pytest.mark.parametrize("module", ["pyarrow", "distributed"])
def test_reproduce_without_its_extra_names_it(module, monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, module, None)
    argv = ["reproduce", "straight", "--sizes", "1", "--trials", "1", "--duration", "1"]
    assert main([*argv, "--workers", "1", "--quiet", "--out", str(tmp_path)]) == 2
    assert install_hint("reproduce") in capsys.readouterr().err
    assert not tmp_path.joinpath("run.json").exists()  # before anything is written
