"""The ``program`` controller's own keys and their checks (no ctypes, no build here).

One coding of the rules for ``program``, ``cflags``, ``stack_kib`` and ``cpu_budget_s``:
the scenario runs them when it is validated (twin/scenario.py), the controller again when
it is made directly (controllers/c_program.py), each naming the key.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

from kilotwin.models import checks

# The bounds of the ``program`` controller's own keys (controllers/c_program.py): its
# stack from c_program's own floor (16 KiB) to 1 GiB (ASSUMPTION: far beyond any Kilobot
# program, whose ATmega328P has 2 KiB of RAM, Rubenstein et al. 2012), and a CPU budget
# per call into it in (0, 3600] s, c_program's own range.
PROGRAM_STACK_KIB = (16, 1_048_576)
PROGRAM_CPU_BUDGET_S = 3600.0

# What a scenario's cflags (and --define) may hold: macros, the optimisation level and
# warnings; never an option that names a file or passes options on (-o, -include, -Wl,).
_ALLOWED_FLAG = re.compile(
    r"-D[A-Za-z_][A-Za-z0-9_]*(=.*)?|-U[A-Za-z_][A-Za-z0-9_]*|"
    r"-O[0-3sgz]?|-Ofast|-W(no-)?[a-z][a-z0-9=-]*|-w",
    re.DOTALL,
)


def cflags_problems(flags: Sequence[str], key: str = "controller_params.cflags") -> list[str]:
    """Why ``flags`` may not be added to a program's build (empty: they may)."""
    problems = []
    for k, flag in enumerate(flags):
        if not isinstance(flag, str) or not _ALLOWED_FLAG.fullmatch(flag) or "\x00" in flag:
            problems.append(
                f"{key}[{k}]: {flag!r} is not allowed: only -DNAME[=VALUE], -UNAME, "
                "-O<level> and warning flags -W<name> (docs/kilolib.md)"
            )
    return problems


def program_params_problems(params: dict) -> list[str]:
    """Problems with the ``program`` controller's ``controller_params`` (each key named),
    found when the scenario is validated rather than when the first module is built."""
    probs = []
    program = params.get("program")
    if isinstance(program, (list, tuple)) and program:  # several .c files of one folder
        for k, f in enumerate(program):
            if not isinstance(f, str) or not f.strip() or "\0" in f or not f.endswith(".c"):
                probs.append(f"controller_params.program[{k}]: expected a .c file, got {f!r}")
    elif not isinstance(program, str) or not program.strip():
        probs.append(
            "controller_params.program: expected the path of a Kilobot C program (a .c file, "
            f"a folder of them, or a list of .c files), got {program!r}"
        )
    elif "\0" in program:
        probs.append(f"controller_params.program: a path without NUL, got {program!r}")
    elif Path(program).is_file() and not Path(program).read_bytes().strip():  # else: the build
        probs.append(f"controller_params.program: {program} is empty (no setup, loop or main)")
    cflags = params.get("cflags", [])
    if isinstance(cflags, str) or not isinstance(cflags, (list, tuple)):
        probs.append(f"controller_params.cflags: expected a list of strings, got {cflags!r}")
    else:
        probs += [
            f"controller_params.cflags[{k}]: expected a one-line string without NUL, got {f!r}"
            for k, f in enumerate(cflags)
            if not (isinstance(f, str) and "\0" not in f and "\n" not in f)
        ] or cflags_problems(cflags)  # the build's allow-list, checked with the scenario
    low, high = PROGRAM_STACK_KIB
    stack = params.get("stack_kib", 256)
    if isinstance(stack, bool) or not isinstance(stack, int) or not low <= stack <= high:
        probs.append(
            f"controller_params.stack_kib: expected a whole number {low}..{high}, got {stack!r}"
        )
    budget = params.get("cpu_budget_s", 2.0)
    if (
        not checks._is_real(budget)
        or not math.isfinite(budget)
        or not 0 < budget <= PROGRAM_CPU_BUDGET_S
    ):
        probs.append(
            f"controller_params.cpu_budget_s: expected a number in (0, {PROGRAM_CPU_BUDGET_S:g}] "
            f"s, got {budget!r}"
        )
    return probs
