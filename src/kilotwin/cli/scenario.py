"""``kilotwin scenario``: the scenario file reference (JSON Schema, Markdown) and the
resolved scenario of a built-in or a file, as JSON that ``run`` reads back."""

from __future__ import annotations

import argparse
import json

from kilotwin.cli.arguments import add_command


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``scenario``."""
    p = add_command(sub, "scenario", _scenario)
    what = p.add_mutually_exclusive_group(required=True)
    for flag, text in (
        ("--schema", "print the JSON Schema of a scenario file"),
        (
            "--markdown",
            "print the reference page (kilotwin scenario --markdown > docs/scenario.md)",
        ),
    ):
        what.add_argument(flag, action="store_true", help=text)
    what.add_argument(
        "--show",
        metavar="NAME|FILE",
        help="print a built-in protocol or a scenario file, resolved, as JSON",
    )


def _scenario(args: argparse.Namespace) -> int:
    """Print the scenario file reference, or a resolved scenario.

    --schema prints the JSON Schema of a scenario file and --markdown the reference
    page docs/scenario.md, both generated from the dataclasses; --show prints a
    built-in protocol or a scenario file with every key resolved, as JSON that
    `kilotwin run FILE.json` accepts.
    """
    if args.schema:
        from kilotwin.twin.scenario_schema import scenario_schema

        print(json.dumps(scenario_schema(), indent=2))
    elif args.markdown:
        from kilotwin.twin.scenario_schema import scenario_markdown

        print(scenario_markdown(), end="")
    else:
        from kilotwin.cli.scenario_options import OVERRIDES, resolve_scenario

        show = argparse.Namespace(scenario=args.show, **dict.fromkeys(OVERRIDES))
        print(json.dumps(resolve_scenario(show).to_mapping(), indent=2))
    return 0
