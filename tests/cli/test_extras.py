"""A lean core: `run` loads none of the optional packages, and a command whose extra is
missing says which extra to install."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from kilotwin import experiments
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


# Issue 27.5: each extra alone works. In a fresh process a meta-path finder refuses every
# optional package that the extra does not list (as if it were not installed); every
# kilotwin module the command's group module reaches (its imports, lazy ones inside
# functions included, followed through kilotwin) must import, and the cheap commands run.
ROOT = Path(__file__).parents[2]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# kilotwin.models -> models/, kilotwin.cli -> src/kilotwin/cli/, ... (as installed)
PACKAGE_DIRS = PROJECT["tool"]["setuptools"]["package-dir"]
# extra -> the group module of its command
COMMANDS = {
    "reproduce": "kilotwin.cli.reproduce",
    "analysis": "kilotwin.cli.analyze",
    "tune": "kilotwin.cli.tune",
    "render": "kilotwin.cli.trial",
    "fmu": "kilotwin.cli.export_fmu",
}
BLOCKER = """\
import importlib.abc, sys
BLOCKED = set({blocked!r})
class Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Blocked())
"""


def _extra_modules(extra: str) -> set[str]:
    """The import names of the optional packages that ``extra`` installs (pyproject.toml)."""
    project = PROJECT["project"]
    names = {
        d.split(">")[0].split("=")[0].split("[")[0].strip().replace("-", "_")
        for d in project["optional-dependencies"][extra]
    }
    return {m for m in OPTIONAL if m in names}


def _file_of(module: str) -> Path | None:
    """The source file of a kilotwin module (None: not one, or a name inside a module)."""
    parts = module.split(".")
    if parts[0] != "kilotwin":
        return None
    package = max(
        (p for p in PACKAGE_DIRS if parts[: len(p.split("."))] == p.split(".")),
        key=len,
        default=None,
    )
    if package is None:
        return None
    base = ROOT.joinpath(PACKAGE_DIRS[package], *parts[len(package.split(".")) :])
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _reached(module: str) -> list[str]:
    """Every kilotwin module ``module`` imports, directly or through others (ast walk)."""
    import ast

    seen, todo = set(), [module]
    while todo:
        name = todo.pop()
        path = _file_of(name)
        if name in seen or path is None:
            continue
        seen.add(name)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                todo.append(node.module)
                todo += [f"{node.module}.{a.name}" for a in node.names]  # a submodule
                if node.module == "kilotwin.experiments":  # a workflow, loaded on first use
                    todo += [experiments.PUBLIC[a.name] for a in node.names]
    return sorted(seen)


def _with_only(extra: str | None, code: str) -> subprocess.CompletedProcess:
    allowed = _extra_modules(extra) if extra else set()
    blocker = BLOCKER.format(blocked=sorted(set(OPTIONAL) - allowed))
    return subprocess.run(
        [sys.executable, "-c", blocker + code], capture_output=True, text=True, cwd=ROOT
    )


def test_the_blocker_refuses_what_the_extra_does_not_list():
    out = _with_only(
        "tune",
        "import optuna, dask\ntry:\n    import casadi\nexcept "
        "ModuleNotFoundError as err:\n    print(err.name)\n",
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["casadi"]
    assert _extra_modules("tune") == {"optuna", "dask", "distributed", "pyarrow"}
    assert _extra_modules("render") == {"imageio", "imageio_ffmpeg"}


def test_the_walk_follows_lazy_imports_into_the_workflows():
    reached = _reached("kilotwin.cli.reproduce")
    assert "kilotwin.experiments.reproduce.workflow" in reached  # inside handle()
    assert "kilotwin.experiments.reproduce.runner" in reached  # through the workflow
    assert "kilotwin.controllers.dmpc" not in _reached("kilotwin.cli.tune")  # by name only


@pytest.mark.parametrize("extra", sorted(COMMANDS))
def test_each_command_imports_with_its_extra_alone(extra):
    modules = _reached(COMMANDS[extra])
    code = (
        "import importlib, json\n"
        "failed = []\n"
        f"for name in {modules!r}:\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except ImportError as err:\n"
        "        failed.append(f'{name}: {err}')\n"
        "print(json.dumps(failed))\n"
    )
    out = _with_only(extra, code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [], extra


def test_the_commands_help_loads_with_no_extra():
    code = "from kilotwin.cli import main\nmain(['--help'])\n"
    out = _with_only(None, code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "reproduce" in out.stdout and "export-fmu" in out.stdout


def test_reproduce_runs_with_the_reproduce_extra_alone(tmp_path):
    code = (
        "import json, sys\n"
        "from kilotwin.cli import main\n"
        "argv = ['reproduce', 'straight', '--sizes', '1', '--trials', '1', '--duration', '1',\n"
        f"        '--workers', '0', '--quiet', '--out', {str(tmp_path)!r}]\n"
        "assert main(argv) == 0\n"
        "print(json.dumps(sorted(m for m in ('optuna', 'casadi') if m in sys.modules)))\n"
    )
    out = _with_only("reproduce", code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
    assert (tmp_path / "results.parquet").is_file() and (tmp_path / "report.md").is_file()
