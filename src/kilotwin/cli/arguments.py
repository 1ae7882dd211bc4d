"""Argument types shared by every ``kilotwin`` subcommand, so that a bad value fails
before any simulation with a message naming the option as the user wrote it.
"""

from __future__ import annotations

import argparse
import inspect
import math
import os
from collections.abc import Callable
from pathlib import Path


def whole_number(text: str, minimum: int = 1) -> int:
    """An int >= ``minimum``."""
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from err
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    return whole_number(text, 1)


def non_negative_int(text: str) -> int:
    return whole_number(text, 0)


# Every count and size a command takes is bounded before anything runs (issue 24.6), and
# ``--help`` shows each bound (HelpFormatter reads ``bounds`` off the type). ASSUMPTION:
# the bounds sit far above what the protocols use (straight 10, circle 5, deform 11
# trials; tune's 40 trials of 2 seeds) and only stop a typo (10**9) from running for days
# or allocating without end.
COUNT_MAX = 10_000  # trials, seeds, starts, hold-out seeds
ITERATIONS_MAX = 1_000_000  # iterations of one computation: map cycles, noise draws, ipopt
WORKERS_MAX = 1_024  # worker processes of a LocalCluster
PORT_MAX = 65_535  # a TCP port
FPS_MAX = 240  # video frames per second
SPEEDUP_RANGE = (1e-4, 1e6)  # simulated seconds per wall-clock or video second (view: 1e-3 is a
# replay nearly frozen, used by its browser test; a render's frame count has its own cap)


def bounded_int(minimum: int, maximum: int) -> Callable[[str], int]:
    """The argument type of a whole number in ``minimum..maximum`` (said in ``--help``)."""

    def parse(text: str) -> int:
        value = whole_number(text, minimum)
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum}, got {value}")
        return value

    parse.bounds = f"{minimum}..{maximum}"
    return parse


def bounded_float(minimum: float, maximum: float) -> Callable[[str], float]:
    """The argument type of a finite number in ``[minimum, maximum]``, ``minimum`` > 0
    (said in ``--help``)."""

    def parse(text: str) -> float:
        value = positive_float(text)
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"must be in [{minimum:g}, {maximum:g}], got {text}")
        return value

    parse.bounds = f"{minimum:g}..{maximum:g}"
    return parse


count = bounded_int(1, COUNT_MAX)  # a number of trials, seeds or starts
optional_count = bounded_int(0, COUNT_MAX)  # the same where 0 means none
iterations = bounded_int(1, ITERATIONS_MAX)
workers = bounded_int(0, WORKERS_MAX)
port = bounded_int(0, PORT_MAX)
fps = bounded_int(1, FPS_MAX)
speedup = bounded_float(*SPEEDUP_RANGE)


def duration(text: str) -> float:
    """A simulated time limit in s: > 0 and at most models.checks.DURATION_MAX_S (one
    simulated day), as a scenario's ``duration_s``."""
    from kilotwin.models.checks import DURATION_MAX_S

    value = positive_float(text)
    if value > DURATION_MAX_S:
        raise argparse.ArgumentTypeError(f"must be <= {DURATION_MAX_S:g} s, got {text}")
    return value


duration.bounds = "at most 86400 s"  # models.checks.DURATION_MAX_S (a test checks it)


def name_text(text: str) -> str:
    """A name that becomes a file or folder name (a study, a scenario): what
    models.checks.file_name_problems accepts."""
    from kilotwin.models.checks import file_name_problems

    problems = file_name_problems(text)
    if problems:
        raise argparse.ArgumentTypeError("; ".join(problems))
    return text


def non_empty(text: str) -> str:
    """Any text but an empty one (or one holding a NUL or a line break)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    if any(c in text for c in "\0\n\r"):
        raise argparse.ArgumentTypeError(f"must be one line without NUL, got {text!r}")
    return text


def seed(text: str) -> int:
    """A seed: a whole number 0 .. 2**31 - 1 (models.checks.SEED_MAX says why), for every
    command alike."""
    from kilotwin.models.checks import SEED_MAX

    value = whole_number(text, 0)
    if value > SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be <= {SEED_MAX} (2**31 - 1), got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (a duration, a stiffness, a speed-up)."""
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from err
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


TEXT_FILE_MAX_BYTES = 16 * 2**20  # a parameter file or a C program: ASSUMPTION, 16 MiB


def existing_file(text: str) -> Path:
    """A text file that exists and reads as UTF-8 (a parameter file, a C program), at most
    TEXT_FILE_MAX_BYTES: a binary or huge file is refused here, naming it."""
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"expected a file, got {text!r}")
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    try:
        if path.stat().st_size > TEXT_FILE_MAX_BYTES:
            raise argparse.ArgumentTypeError(
                f"{text}: larger than {TEXT_FILE_MAX_BYTES // 2**20} MiB, not a text file "
                "kilotwin reads"
            )
        data = path.read_bytes()
    except OSError as err:
        raise argparse.ArgumentTypeError(f"{text}: {err.strerror or err}") from err
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise argparse.ArgumentTypeError(
            f"{text}:{line}: not UTF-8 text (byte 0x{data[err.start]:02x})"
        ) from err
    return path


def existing_program(text: str) -> Path:
    """A C program: a ``.c`` text file (:func:`existing_file`) or a folder of them."""
    if text and "\0" not in text and Path(text).is_dir():
        if not any(p.is_file() for p in Path(text).glob("*.c")):
            raise argparse.ArgumentTypeError(f"{text}: a folder without a .c file")
        return Path(text)
    return existing_file(text)


def _writable_below(path: Path) -> str | None:
    """Why nothing can be created at ``path`` (its nearest existing ancestor is a file or
    is not writable), or None."""
    import os

    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is a file, not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{parent} is not writable"
    return None


def output_dir(text: str) -> Path:
    """A folder to write into: absent (it is created) or a folder, somewhere writable."""
    import os

    if not text.strip():  # Path("") is the current folder: never write there by accident
        raise argparse.ArgumentTypeError("expected a folder, got ''")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder")
    if path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text} is not writable")
    problem = None if path.is_dir() else _writable_below(path)
    if problem:
        raise argparse.ArgumentTypeError(f"cannot create {text}: {problem}")
    return path


def output_file(text: str) -> Path:
    """A file to write: absent or a file (replaced), in a folder that can be written."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file name, got ''")
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    problem = _writable_below(path)
    if problem:
        raise argparse.ArgumentTypeError(f"cannot write {text}: {problem}")
    return path


def size(text: str, allow_single: bool = True) -> tuple[int, int]:
    """'RxC' (or 'N' for N x N) -> (rows, cols), with the lattice checks of spec 2.1."""
    from kilotwin.models.layout import layout_problems

    parts = text.lower().split("x")
    try:
        dims = [int(p) for p in parts]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected RxC such as 3x3, got {text!r}") from err
    if len(dims) == 1:
        dims = dims * 2
    if len(dims) != 2:
        raise argparse.ArgumentTypeError(f"expected RxC such as 3x3, got {text!r}")
    problems = layout_problems(*dims)
    if not problems and not allow_single and dims[0] * dims[1] == 1:
        problems.append("a 1 x 1 robot has no lattice; use at least 2x2")
    if problems:
        raise argparse.ArgumentTypeError("; ".join(problems))
    return dims[0], dims[1]


def lattice_size(text: str) -> tuple[int, int]:
    """A size with a lattice: at least 2 x 2, and no side longer than fits the twin's
    2 m arena at rest spacing (the analyses are of robots the twin can run; a larger one
    would only allocate a huge stiffness matrix)."""
    from kilotwin.models.kilobot import KilobotParams
    from kilotwin.models.layout import max_side
    from kilotwin.twin.scenario import ArenaConfig

    rows, cols = size(text, allow_single=False)
    kb, arena_m = KilobotParams(), ArenaConfig().size_m
    largest = max_side(arena_m, kb.rest_spacing_m, kb.holder_radius_m)
    if max(rows, cols) > largest:
        raise argparse.ArgumentTypeError(
            f"a {rows}x{cols} lattice does not fit the {arena_m:g} m arena "
            f"(at most {largest} a side)"
        )
    return rows, cols


# What every command returns (also in `kilotwin --help` and the README).
EXIT_CODES: dict[int, str] = {
    0: "done (a trial that timed out without success still exits 0: read its status)",
    1: "done, but some trials raised (reproduce, tune) or the FMU failed validation",
    2: "bad input or a missing extra: nothing was run",
    3: "the trial diverged or its C program crashed (run), the module diverged (calibrate)",
    130: "interrupted (reproduce, tune, sensitivity: rerun the same command to continue)",
}
INTERRUPTED = 130


def interrupted(what_is_kept: str) -> int:
    """Say what an interrupted batch kept and how to go on; the exit code (130)."""
    import sys

    print(f"\ninterrupted: {what_is_kept}; rerun the same command to continue", file=sys.stderr)
    return INTERRUPTED


EXIT_CODES_TEXT = "exit codes: " + "; ".join(f"{k} {v}" for k, v in EXIT_CODES.items())


class HelpFormatter(argparse.HelpFormatter):
    """Every option's default shown one way, ``(default: X)``, unless its help already
    says what the default is (a computed one, written ``(default: ...)`` by hand)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        lazy = getattr(action, "lazy_help", None)
        text = lazy() if lazy is not None else action.help or ""
        bounds = getattr(action.type, "bounds", None)
        if bounds and "[" not in text:
            text = f"{text} [{bounds}]"
        default = action.default
        if (
            "(default" in text
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or action.option_strings == []
            or isinstance(action, (argparse._HelpAction, argparse._VersionAction))
        ):
            return text
        if isinstance(default, (list, tuple)) and len(default) == 2:
            shown = "{}x{}".format(*default)  # a lattice size
        else:
            shown = "%(default)s"
        return f"{text} (default: {shown})".strip()


def add_command(
    sub: argparse._SubParsersAction, name: str, handler: Callable, extra: str = ""
) -> argparse.ArgumentParser:
    """A sub-command whose texts are its handler's docstring: the first paragraph is the
    one-line help, the rest the description (``extra`` appended, for computed facts)."""
    doc = inspect.cleandoc(handler.__doc__ or "")
    short, _, rest = doc.partition("\n\n")
    description = " ".join(rest.split()) or short
    help_line = short.rstrip(".")
    help_line = help_line[:1].lower() + help_line[1:]
    p = sub.add_parser(
        name,
        help=help_line,
        description=f"{description} {extra}".strip(),
        formatter_class=HelpFormatter,
        epilog=EXIT_CODES_TEXT,
    )
    p.set_defaults(handler=handler)
    return p


def options(args: argparse.Namespace, *names: str) -> dict:
    """The parsed options ``names`` as keywords of the settings or workflow they go to."""
    return {name: getattr(args, name) for name in names}


def add_batch_options(
    p: argparse.ArgumentParser,
    duration_help: str,
    out_help: str,
    *,
    out_required: bool = False,
    seed_help: str = "base seed",
    quiet_help: str = "no progress bar",
) -> None:
    """``--duration``, ``--seed``, ``--out`` and ``--quiet`` of the batch commands
    (reproduce, tune, sensitivity): each trial's time limit, the seed the trials' seeds
    derive from, the results folder and no progress output."""
    p.add_argument("--duration", type=duration, metavar="SECONDS", help=duration_help)
    p.add_argument("--seed", type=seed, default=0, metavar="N", help=seed_help)
    p.add_argument("--out", type=output_dir, required=out_required, metavar="DIR", help=out_help)
    p.add_argument("--quiet", action="store_true", help=quiet_help)


CONTROLLER_METAVAR = "NAME|MODULE:CLASS|FILE.py:CLASS"


def add_workers_option(p: argparse.ArgumentParser) -> None:
    """``--workers N``: LocalCluster worker processes (0: in this process, no Dask)."""
    p.add_argument(
        "--workers",
        type=workers,
        default=os.cpu_count() or 1,
        metavar="N",
        help="LocalCluster worker processes; 0: in this process, no Dask "
        "(default: CPU count, here %(default)s)",
    )


def add_controller_option(p: argparse.ArgumentParser, default_text: str) -> None:
    """``--controller``: a registered name, ``package.module:ClassName`` or
    ``path/to/file.py:ClassName`` (resolved when the scenario is validated)."""

    def help_text() -> str:  # built when help is shown: listing plugins reads the metadata
        from kilotwin.controllers.base import registered_names

        return (
            f"controller: registered {', '.join(registered_names())}; or your own class as "
            f"package.module:ClassName or path/to/file.py:ClassName (default: {default_text})"
        )

    action = p.add_argument(
        "--controller", type=non_empty, metavar=CONTROLLER_METAVAR, help="controller"
    )
    action.lazy_help = help_text


def define_value(text: str) -> tuple[str, str]:
    """``NAME=VALUE`` of ``run --define``: (NAME, VALUE), NAME a C identifier."""
    from kilotwin.controllers.c_build import C_IDENTIFIER

    name, eq, value = text.partition("=")
    if not eq or not value.strip():
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE (built as -DNAME=VALUE), got {text!r}"
        )
    if any(c in value for c in "\0\n\r"):
        raise argparse.ArgumentTypeError(
            f"the value of {name} must be one line without NUL (a -D flag), got {text!r}"
        )
    if not C_IDENTIFIER.match(name):
        raise argparse.ArgumentTypeError(
            f"{name!r} is not a C identifier ([A-Za-z_][A-Za-z0-9_]*), in {text!r}"
        )
    return name, value


def define_range(text: str):
    """``NAME=LOW:HIGH`` (a float) or ``NAME=LOW:HIGH:int`` of ``tune --define``: a Define."""
    from kilotwin.experiments.tuning.defines import Define

    usage = f"expected NAME=LOW:HIGH or NAME=LOW:HIGH:int, got {text!r}"
    name, eq, box = text.partition("=")
    parts = box.split(":")
    if not eq or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("int", "float")):
        raise argparse.ArgumentTypeError(usage)
    integer = len(parts) == 3 and parts[2] == "int"
    try:
        low, high = (int(p) if integer else float(p) for p in parts[:2])
    except ValueError:
        kind = "whole numbers (:int)" if integer else "numbers"
        raise argparse.ArgumentTypeError(f"LOW and HIGH must be {kind}, got {text!r}") from None
    define = Define(name, low, high, integer)
    problems = define.problems()
    if problems:
        raise argparse.ArgumentTypeError("; ".join(problems))
    return define
