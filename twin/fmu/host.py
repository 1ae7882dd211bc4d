"""A plain FMI 2 host in C, shipped with the package: built with cc, run on an FMU.

``c/fmi2_host.c`` is what a non-Python co-simulation master does (dlopen the binary,
fmi2Instantiate .. fmi2DoStep, fmi2GetReal), with nothing of Python: no LD_PRELOAD,
no PythonFMU call. :func:`run_host` unzips the FMU, reads the value references from
its model description (no FMPy), builds the host once (cached by its source) and
runs it; ``kilotwin fmu-host FILE.fmu`` is its command line.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from kilotwin.controllers.c_build import cache_dir, find_compiler
from kilotwin.models import checks

HOST_SOURCE = Path(__file__).with_name("c") / "fmi2_host.c"
DEFAULT_OUTPUTS = ("com_x_m", "com_y_m", "heading_rad")


def build_host() -> Path:
    """The compiled host (built now with the system C compiler unless cached)."""
    compiler = find_compiler()
    if compiler is None:
        raise checks.ParameterError(["no C compiler (cc, or $CC) to build the host"], "fmu-host")
    source = HOST_SOURCE.read_bytes()
    key = hashlib.sha256(source + compiler.encode()).hexdigest()[:16]
    exe = cache_dir() / "fmu-host" / key / "fmi2_host"
    if exe.is_file():
        return exe
    exe.parent.mkdir(parents=True, exist_ok=True)
    staged = exe.with_name(f".fmi2_host.{os.getpid()}.tmp")
    command = [compiler, "-O2", "-Wall", "-Werror", "-o", str(staged), str(HOST_SOURCE), "-ldl"]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        staged.unlink(missing_ok=True)  # a failed compile may leave a partial file
        raise checks.ParameterError([f"the host did not build: {done.stderr.strip()}"], "fmu-host")
    staged.replace(exe)  # whole, so a second build at once finds one or the other
    return exe


@dataclass(frozen=True)
class HostRun:
    """What the host printed: one row (time, then the outputs) per communication point."""

    names: tuple[str, ...]
    rows: list[list[float]]
    returncode: int
    stderr: str


def _model(fmu: Path) -> tuple[str, str, dict[str, tuple[int, str, str]]]:
    """(model identifier, guid, name -> (value reference, type, causality)) of ``fmu``."""
    try:
        with zipfile.ZipFile(fmu) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError) as err:
        raise checks.ParameterError([f"{fmu}: not an FMU ({err})"], "fmu-host") from err
    cosim = root.find("CoSimulation")
    if cosim is None:
        raise checks.ParameterError([f"{fmu}: not a co-simulation FMU"], "fmu-host")
    variables = {}
    for sv in root.find("ModelVariables"):
        kind = next((child.tag for child in sv), "")
        variables[sv.get("name")] = (int(sv.get("valueReference")), kind, sv.get("causality"))
    return cosim.get("modelIdentifier"), root.get("guid"), variables


def run_host(
    fmu: str | Path,
    step_s: float = 0.5,
    n_steps: int = 4,
    seed: int = 0,
    outputs: Sequence[str] = DEFAULT_OUTPUTS,
    env: dict[str, str] | None = None,
) -> HostRun:
    """Run the C host on ``fmu``: seed set, ``n_steps`` steps of ``step_s``, the Real
    ``outputs`` read after initialisation and after every step."""
    fmu = Path(fmu)
    identifier, guid, variables = _model(fmu)
    problems = [
        f"--output {name}: the FMU has no such variable{checks.suggest(name, variables)}"
        for name in outputs
        if name not in variables
    ]
    problems += [
        f"--output {name}: not a Real (the host reads Reals only)"
        for name in outputs
        if name in variables and variables[name][1] != "Real"
    ]
    if "seed" not in variables:
        problems.append(f"{fmu}: has no seed parameter (not an FMU exported by kilotwin?)")
    checks.raise_if(problems, "fmu-host")
    exe = build_host()
    with tempfile.TemporaryDirectory(prefix="kilotwin-fmu-host-") as tmp:
        unzipped = Path(tmp) / "fmu"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unzipped)
        args = [str(exe), str(unzipped), identifier, guid, repr(step_s), str(n_steps), str(seed)]
        args += [str(variables["seed"][0]), *(str(variables[n][0]) for n in outputs)]
        done = subprocess.run(args, capture_output=True, text=True, env=env, cwd=tmp)
    rows = [[float(x) for x in line.split()] for line in done.stdout.splitlines() if line]
    return HostRun(tuple(outputs), rows, done.returncode, done.stderr)
