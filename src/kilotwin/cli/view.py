"""``kilotwin view``: watch a trial in the browser, live or recorded."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kilotwin.cli.arguments import add_command, port, speedup
from kilotwin.cli.scenario_options import (
    add_program_options,
    add_scenario_overrides,
    resolve_scenario,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``view``."""
    p = add_command(sub, "view", _view)
    p.add_argument(
        "target",
        metavar="NAME|FILE|RUN_DIR",
        help="a scenario (built-in name or file) to run live, or a run folder to replay",
    )
    add_scenario_overrides(
        p, "random seed (default: the scenario's, 0)", "time limit (default: the scenario's)"
    )
    add_program_options(
        p, "run this Kilobot C program on every module (controller 'program'; docs/kilolib.md)"
    )
    p.add_argument(
        "--port",
        type=port,
        default=0,
        metavar="PORT",
        help="HTTP port; 0: the first free port from 8080",
    )
    p.add_argument(
        "--speedup",
        type=speedup,
        default=10.0,
        metavar="X",
        help="simulated seconds per wall-clock second at the start (the page's "
        "slower / faster buttons and the -/+ keys change it)",
    )
    p.add_argument(
        "--public",
        action="store_true",
        help="accept connections from other machines (default: this machine only)",
    )


def _view(args: argparse.Namespace) -> int:
    """Watch a trial in the browser, live or recorded.

    With a scenario, serve the trial live: it waits, paused at t = 0, until a browser
    opens the page, then plays; with a run folder written by `kilotwin run`, replay it
    with a time slider. Prints the URL to open. Play/pause (Space), step (Right arrow),
    restart (Backspace) and speed (-/+) from the page or the keyboard. Robots are
    coloured by their LED (the legend says what each colour means) or by position
    class (a replay without LEDs); springs, the CoM's and each module's trail, the ARK
    path, the finish line and the simulated time are shown. Ctrl+C ends it.
    """
    from kilotwin.twin.view.sources import LiveSource, RecordedSource
    from kilotwin.twin.view.studio import serve

    if args.port and not _port_free(args.port, args.public):
        print(
            f"kilotwin view: --port {args.port} is in use; pick another, or 0 for the first "
            "free one from 8080",
            file=sys.stderr,
        )
        return 2
    target = Path(args.target)
    if target.is_dir():
        scenario_flags = [
            f"--{k}"
            for k in ("size", "fidelity", "controller", "params", "seed", "duration", "program")
            if getattr(args, k) is not None
        ]
        if args.defines:
            scenario_flags.append("--define")
        if scenario_flags:
            print(
                f"kilotwin view: {', '.join(scenario_flags)} cannot change a recorded run "
                f"({target})",
                file=sys.stderr,
            )
            return 2
        try:
            source = RecordedSource(target)
        except (FileNotFoundError, ValueError) as err:
            print(f"kilotwin view: {err}", file=sys.stderr)
            return 2
    else:
        source = LiveSource(resolve_scenario(_as_scenario_args(args)))

    def ready(url: str) -> None:
        waits = "the trial waits at t = 0 until the page is open"
        print(f"kilotwin view: open {url} ({waits})", flush=True)

    def connected() -> None:
        print(
            f"kilotwin view: a browser shows the page; playing from t = {source.time_s:g} s",
            flush=True,
        )

    try:
        serve(
            source,
            port=args.port,
            public=args.public,
            speedup=args.speedup,
            on_ready=ready,
            on_connect=connected,
        )
    except KeyboardInterrupt:
        pass
    return 0


def _port_free(port: int, public: bool) -> bool:
    """Whether ``port`` can be bound now (checked before any simulation starts)."""
    import socket

    family, host = (socket.AF_INET6, "::") if public else (socket.AF_INET, "127.0.0.1")
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def _as_scenario_args(args: argparse.Namespace) -> argparse.Namespace:
    """The namespace ``resolve_scenario`` reads (it names the scenario ``scenario``)."""
    return argparse.Namespace(**{**vars(args), "scenario": args.target})
