"""Start-up: the `kilotwin` command skips MuJoCo's OpenGL set-up where nothing renders."""

import os
import subprocess
import sys

from kilotwin.cli import main

_PROBE = """
import os, sys
sys.argv = ["kilotwin", *sys.argv[1:]]
from kilotwin.cli import main
code = main()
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


def test_run_as_a_command_loads_no_glfw(tmp_path):
    argv = ("run", "straight", "--size", "1x1", "--duration", "0.05", "--quiet", "--out", "r")
    assert _probe(tmp_path, *argv) == ["0", "disable", "False"]
    assert (tmp_path / "r" / "summary.json").is_file()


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
