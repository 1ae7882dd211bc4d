"""``kilotwin sensitivity``: lattice speed, success and distortion over the sourced ranges."""

from __future__ import annotations

import argparse

from kilotwin.cli.arguments import (
    add_batch_options,
    add_command,
    add_workers_option,
    count,
    interrupted,
    optional_count,
    options,
    size,
)
from kilotwin.models.fidelity import FIDELITIES


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``sensitivity``."""
    from kilotwin.experiments.sensitivity.ranges import DEFAULT_PARAMETERS

    p = add_command(
        sub,
        "sensitivity",
        _sensitivity,
        extra=f"Parameters (docs/models.md, 'Sourced parameter ranges'): "
        f"{', '.join(DEFAULT_PARAMETERS)}.",
    )
    p.add_argument("--size", type=size, required=True, metavar="RxC", help="lattice size")
    p.add_argument(
        "--trials", type=count, required=True, metavar="N", help="trials per configuration"
    )
    p.add_argument(
        "--protocol",
        default="straight",
        choices=("straight", "circle", "deform"),
        help="built-in protocol (default: %(default)s)",
    )
    p.add_argument(
        "--fidelity",
        default="planar",
        choices=sorted(FIDELITIES),
        help="physics level (default: %(default)s)",
    )
    p.add_argument(
        "--parameters",
        nargs="+",
        metavar="NAME",
        help="parameters to vary (default: every scenario-field row of the table)",
    )
    p.add_argument(
        "--combine",
        type=optional_count,
        default=3,
        metavar="K",
        help="the K strongest together at their slower ends (default: %(default)s)",
    )
    add_workers_option(p)
    add_batch_options(
        p,
        "time limit per trial (default: the protocol's)",
        "output folder",
        out_required=True,
        seed_help="seed of trial 0 (default: %(default)s)",
        quiet_help="no line per finished trial",
    )


def _sensitivity(args: argparse.Namespace) -> int:
    """Vary each sourced parameter across its range, then the strongest together.

    One at a time, each parameter at the low and the high end of its sourced range (the
    others at default) and the baseline, then the K strongest (largest change of the mean
    lattice speed) together at their slower ends. Per configuration: mean lattice speed
    (cm/s), success rate and final distortion (deg), printed and written to
    DIR/sensitivity.csv and .json, with DIR/tornado.png. One record per trial in
    DIR/trials as it finishes: rerun the same command to resume. Exit code 130 when
    interrupted.
    """
    from kilotwin.experiments import Interrupted, SensitivitySettings, sensitivity
    from kilotwin.experiments.sensitivity.ranges import DEFAULT_PARAMETERS

    settings = SensitivitySettings(
        *args.size,
        **options(args, "trials", "protocol", "fidelity", "seed", "combine"),
        duration_s=args.duration,
        parameters=tuple(args.parameters) if args.parameters else DEFAULT_PARAMETERS,
    )
    line = None if args.quiet else _line
    try:
        result = sensitivity(settings, args.out, workers=args.workers, on_record=line)
    except Interrupted as err:
        return interrupted(err.kept)
    return _said(result, args.out)


def _line(record: dict) -> None:
    """One finished trial."""
    speed = 100 * record["speed_m_s"]
    print(
        f"  {record['config']} #{record['trial']}: {speed:.3f} cm/s, {record['status']}", flush=True
    )


def _said(result, out) -> int:
    """Print the table and what was written; the exit code (0)."""
    from kilotwin.experiments.sensitivity.report import markdown_table

    settings, study = result.settings, result.study
    print(
        f"{settings.size} {settings.protocol}, {settings.fidelity}, {settings.trials} trials per "
        f"configuration; ran {study.ran} of {study.planned} trials now"
    )
    print(markdown_table(result.rows))
    if study.strongest:
        print(f"strongest: {', '.join(study.strongest)}")
    print(f"wrote {out}/sensitivity.csv, sensitivity.json, tornado.png")
    return 0
