"""A Kilobot C program tuned through its preprocessor constants (``tune --program``).

The program travels to the workers as text, with the headers of its own folder it
includes (as ``reproduce --program``), and each trial builds it with ``-DNAME=value``
per searched constant (controllers/c_build.py caches every build by content and flags).
Before a study starts, :func:`program_problems` builds it at both corners of the box and
checks that each ``-DNAME`` reaches the program: a name it never mentions, or one it
defines again without ``#ifndef``, would make a study search nothing.
"""

from __future__ import annotations

import re
from pathlib import Path

from kilotwin.controllers.c_source import ProgramSource, unmentioned_defines
from kilotwin.experiments.tuning.defines import DefinesSpace


def _as_given(text: str, copy: str, program: ProgramSource) -> str:
    """Compiler messages about the temporary copy (and its headers), naming the user's files."""
    text = text.replace(copy, program.path)
    return text.replace(str(Path(copy).parent) + "/", str(Path(program.path).parent) + "/")


def program_problems(
    program: ProgramSource, space: DefinesSpace
) -> tuple[list[str], dict[str, str | None]]:
    """(why the study cannot run, the program's own value of each constant or None).

    Builds the program as the workers will (its text and headers) with every constant at its
    low bound and at its high bound, and reads back, with ``cc -E -dM``, the value each
    ``-DNAME`` ended with: a program that defines NAME itself (without ``#ifndef NAME``)
    or ``#undef``\\s it would ignore the search.
    """
    from kilotwin.controllers.c_build import ProgramBuildError, build_program, program_macros

    probs = unmentioned_defines(space.names, program)
    corners = {
        "low": {d.name: d.low for d in space.dims},
        "high": {d.name: d.high for d in space.dims},
    }
    with program.materialised() as copy:
        for corner, values in corners.items():
            flags = space.cflags(values)
            try:
                build_program(copy, flags)
                built = program_macros(copy, flags)
            except ProgramBuildError as err:
                what = _as_given("; ".join(err.problems), copy, program)
                at = f"every --define at its {corner} bound: {' '.join(flags)}"
                return [*probs, f"--program {program.path} ({at}): {what}"], {}
            for d, flag in zip(space.dims, flags, strict=True):
                given = flag.split("=", 1)[1]
                if corner == "low" and built.get(d.name) != given:
                    probs.append(
                        f"--define {d.name}: {program.path} ends with {d.name} = "
                        f"{built.get(d.name, '(undefined)')!r}, not the {given!r} "
                        f"given: guard its own #define with #ifndef {d.name} ... #endif"
                    )
        own = program_macros(copy)  # builds at both corners: preprocesses without them
    return probs, {d.name: own.get(d.name) for d in space.dims}


def number_or_none(text: str | None) -> int | float | None:
    """A macro's value as a number when it is a plain int or float literal, else None."""
    if text is None:
        return None
    text = text.strip()
    while text.startswith("(") and text.endswith(")"):
        text = text[1:-1].strip()
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    try:
        return float(text) if re.fullmatch(r"[+-]?[\d.eE+-]+", text) else None
    except ValueError:
        return None


def default_set(
    space: DefinesSpace, defaults: dict[str, str | None]
) -> dict[str, int | float] | None:
    """The program's own values of the searched constants, when each is a plain number of
    its define's kind (the report's comparison; inside the box, the study's first trial)."""
    values = {}
    for d in space.dims:
        value = number_or_none(defaults.get(d.name))
        if value is None or (d.integer and not isinstance(value, int)):
            return None
        values[d.name] = int(value) if d.integer else float(value)
    return values
