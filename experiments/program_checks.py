"""Checks of a Kilobot C program and its ``-DNAME=VALUE`` constants before any trial runs
(reproduce, tune and the command line's ``--program``/``--define``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def define_flags(defines) -> list[str]:
    """The ``-DNAME=VALUE`` flags of (NAME, VALUE) pairs (``--define``), in their order."""
    return [f"-D{name}={value}" for name, value in defines or ()]


def flag_defines(cflags: Sequence[str]) -> list[tuple[str, str]]:
    """The (NAME, VALUE) pairs of ``-DNAME=VALUE`` flags: :func:`define_flags` undone."""
    pairs = (flag.removeprefix("-D").partition("=") for flag in cflags if flag.startswith("-D"))
    return [(name, value) for name, _, value in pairs]


def defines_given_twice(names: Sequence[str]) -> list[str]:
    """A problem for each ``--define`` name given more than once (run's, tune's)."""
    return [f"--define {n}: given twice" for n in sorted(set(names)) if names.count(n) > 1]


def define_problems(program: str | Path | list[str], defines) -> list[str]:
    """Each ``--define`` name given twice, each that the program (with the headers of its
    folder it includes) never mentions, and each whose value the program's own unguarded
    ``#define`` would replace; none of the latter when the program is missing (the build
    names that)."""
    from kilotwin.controllers.c_build import ProgramBuildError
    from kilotwin.controllers.c_source import (
        ProgramSource,
        ineffective_defines,
        unmentioned_defines,
    )

    names = [name for name, _ in defines or ()]
    twice = defines_given_twice(names)
    if not defines:
        return twice
    try:
        source = ProgramSource.read(program)
    except ProgramBuildError:  # no such file: the build names it
        return twice
    unmentioned = unmentioned_defines(names, source)
    return twice + (unmentioned or ineffective_defines(program, defines))


def program_build_problems(program: str | list[str], cflags: Sequence[str], defines) -> list[str]:
    """Why the C program cannot run in the trials (a ``--define`` it never mentions, or
    it does not build with ``cflags``), found here before any worker starts; the build
    is cached, so the workers load it."""
    from kilotwin.controllers.c_build import ProgramBuildError, build_program

    problems = define_problems(program, defines)
    try:
        build_program(program, cflags)
    except ProgramBuildError as err:
        problems += [f"--program {program}: {p}" for p in err.problems]
    return problems
