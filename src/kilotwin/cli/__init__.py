"""The ``kilotwin`` command line: one small module per command group, each thin.

Every group module has ``register(sub)``, which adds its parser(s) and sets a
``handler(args) -> int``; handlers parse nothing themselves and call library functions.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from kilotwin.models.checks import ParameterError

# The command groups, in the order `kilotwin --help` lists them.
GROUPS: tuple[str, ...] = (
    "kilotwin.cli.trial",  # run, render
    "kilotwin.cli.view",
    "kilotwin.cli.calibrate",
    "kilotwin.cli.analyze",
    "kilotwin.cli.reproduce",
    "kilotwin.cli.export_fmu",
    "kilotwin.cli.fmu_host",  # fmu-host: the shipped C host runs an FMU
    "kilotwin.cli.tune",
    "kilotwin.cli.compare_levels",
    "kilotwin.cli.sensitivity",
    "kilotwin.cli.scenario",
)


def build_parser() -> argparse.ArgumentParser:
    from kilotwin import __version__
    from kilotwin.cli.arguments import EXIT_CODES_TEXT, HelpFormatter

    parser = argparse.ArgumentParser(
        prog="kilotwin",
        description="Digital twin of the Kilobot Soft Robot (MuJoCo physics, per-module "
        "firmware, IR channel, overhead tracker and ARK).",
        epilog=EXIT_CODES_TEXT,
        formatter_class=HelpFormatter,
    )
    # --version alone: an action="version" would exit 0 before the rest is parsed, so
    # `kilotwin --version --bogus` would pass; main() prints it once the line parsed whole
    parser.add_argument(
        "--version", action="store_true", help=f"print the version (kilotwin {__version__})"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in GROUPS:
        importlib.import_module(module).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import os

    whole_process = argv is None  # the `kilotwin` command itself, not a caller in Python
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["render"]:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports MuJoCo
    elif whole_process and argv[:1] != ["view"]:  # no other command draws with OpenGL:
        os.environ.setdefault("MUJOCO_GL", "disable")  # no GLFW library search (0.1 s CPU)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv  # as given: a command that runs itself again in a child (run --check-memory)
    if args.version:
        if args.command is not None:
            parser.error(f"--version takes no command, got {args.command!r}")
        from kilotwin import __version__

        print(f"kilotwin {__version__}")
        parser.exit()  # SystemExit(0), as argparse's own --version
    if args.command is None:
        parser.error("the following arguments are required: COMMAND")
    try:
        code = args.handler(args)
        if whole_process and args.command == "run":  # its files are closed and renamed:
            import logging

            logging.shutdown()  # what atexit would flush: the logging handlers and streams,
            sys.stdout.flush()  # then skip the interpreter's teardown of MuJoCo and
            sys.stderr.flush()  # matplotlib (0.15 to 0.2 s of CPU after a short trial)
            os._exit(code)
        return code
    except ParameterError as err:
        print(f"kilotwin {args.command}: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file that cannot be read or written: name it, in one line
        where = f"{err.filename}: " if err.filename else ""
        print(f"kilotwin {args.command}: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:
        extra = missing_extra(err)
        if extra is None:
            if (err.name or "").startswith("kilotwin"):
                raise  # our own bug: keep the traceback
            print(f"kilotwin {args.command}: {err}", file=sys.stderr)
            return 2
        from kilotwin.cli.install_hint import install_hint  # as kilotwin was installed

        print(
            f"kilotwin {args.command}: needs the package {err.name!r}, which comes with the "
            f"{extra!r} extra: {install_hint(extra)}",
            file=sys.stderr,
        )
        return 2


# Optional packages (top-level import name) -> the extra of pyproject.toml that has them.
EXTRAS: dict[str, str] = {
    "dask": "reproduce",
    "distributed": "reproduce",
    "pyarrow": "reproduce",
    "casadi": "analysis",
    "optuna": "tune",
    "imageio": "render",
    "imageio_ffmpeg": "render",
    "pythonfmu": "fmu",
    "fmpy": "fmu",
}


def missing_extra(err: ModuleNotFoundError) -> str | None:
    """The extra that installs the module ``err`` could not import, or None."""
    return EXTRAS.get((err.name or "").split(".")[0])
