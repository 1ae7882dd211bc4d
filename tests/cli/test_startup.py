"""Start-up: the `kilotwin` command skips MuJoCo's OpenGL set-up where nothing renders,
and `run` skips the interpreter's teardown once its files are written."""

import os
import subprocess
import sys

from kilotwin.cli import main

_PROBE = """
import os, sys
sys.argv = ["kilotwin", *sys.argv[1:]]
from kilotwin.cli import main
code = main()
import mujoco  # after main(): as the command's own imports would
print(code, os.environ.get("MUJOCO_GL"), "glfw" in sys.modules)
"""


def _probe(tmp_path, *argv, env=None):
    env = {k: v for k, v in (env or os.environ).items() if k != "MUJOCO_GL"}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, *argv],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=True,
    )
    return out.stdout.split()[-3:]


def test_a_command_loads_no_glfw(tmp_path):
    assert _probe(tmp_path, "scenario", "--show", "straight") == ["0", "disable", "False"]


def test_run_as_a_command_prints_writes_and_exits_with_its_code(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    argv = ["run", "straight", "--size", "1x1", "--duration", "0.5", "--quiet", "--out", "r"]
    out = subprocess.run(
        [sys.executable, "-m", "kilotwin", *argv],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1].startswith("wrote r/summary.json")
    names = {"summary.json", "trajectory.npz", "trajectory.png", "scenario.json", "model.xml"}
    assert names <= {p.name for p in (tmp_path / "r").iterdir()}
    assert not list((tmp_path / "r").glob(".*.tmp"))


def test_a_users_choice_of_gl_is_kept(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    argv = ["-c", _PROBE, "scenario", "--show", "straight"]
    out = subprocess.run(
        [sys.executable, *argv], capture_output=True, text=True, env=env, cwd=tmp_path, check=True
    )
    assert out.stdout.split()[-3:-1] == ["0", "egl"]


def test_main_called_from_python_leaves_the_environment_alone(tmp_path, monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    assert main(["scenario", "--show", "straight"]) == 0
    assert "MUJOCO_GL" not in os.environ
