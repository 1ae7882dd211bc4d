"""``kilotwin compare-levels``: one scenario and its seeds at each fidelity level, compared."""

from __future__ import annotations

import argparse
import json

from kilotwin.cli.arguments import add_command, count, duration, output_dir, size
from kilotwin.models.fidelity import FIDELITIES


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``compare-levels``."""
    p = add_command(sub, "compare-levels", _compare_levels)
    p.add_argument("--size", type=size, required=True, metavar="RxC", help="lattice size")
    p.add_argument("--seeds", type=count, default=3, metavar="N", help="seeds 0..N-1")
    p.add_argument(
        "--duration", type=duration, default=30.0, metavar="SECONDS", help="trial length"
    )
    p.add_argument("--levels", nargs="+", choices=sorted(FIDELITIES), help="levels (default: all)")
    p.add_argument(
        "--scenario", default="straight", metavar="NAME", help="built-in scenario to run"
    )
    p.add_argument("--json", action="store_true", help="print the per-level figures as JSON")
    p.add_argument("--out", type=output_dir, required=True, metavar="DIR", help="output folder")


def _compare_levels(args: argparse.Namespace) -> int:
    """Run the same scenario and seeds at each fidelity level and compare them.

    Run a built-in scenario (default straight) with the same seeds at each level and
    report, per level, mean speed (spec 3.1, and its net form over 10 s samples, over all
    seeds and the successful ones), final distortion, heading drift and the RMS separation
    of the CoM path from the highest level's (same seed). Writes DIR/compare_levels.json
    and DIR/com_paths.png.
    """
    from kilotwin.experiments import CompareConfig, compare_levels
    from kilotwin.experiments.compare_levels import brief, table

    config = CompareConfig(
        *args.size,
        seeds=args.seeds,
        duration_s=args.duration,
        levels=tuple(args.levels) if args.levels else tuple(FIDELITIES),
        scenario=args.scenario,
    ).validate()
    result = compare_levels(config, args.out)
    if args.json:
        print(json.dumps(brief(result)))
        return 0
    print(f"{result['size']} {result['scenario']}, {args.duration:g} s, seeds {result['seeds']}")
    print(table(result))
    print(f"wrote {args.out}/compare_levels.json, com_paths.png")
    return 0
