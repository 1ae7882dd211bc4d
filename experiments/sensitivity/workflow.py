"""``sensitivity()``: the one-at-a-time sweep over the sourced ranges and the strongest
combined, from settings to the table and the tornado figure.

What ``kilotwin sensitivity`` runs (the command only parses, calls this and prints).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from kilotwin.experiments.interrupt import Interrupted
from kilotwin.experiments.sensitivity.study import SensitivitySettings, StudyResult


@dataclass(frozen=True)
class SensitivityResult:
    """What a :func:`sensitivity` call did, its table rows and the files written."""

    settings: SensitivitySettings
    study: StudyResult  # planned, ran, records, configs, strongest
    rows: list[dict]  # one per configuration: speed, success rate, distortion (report.COLUMNS)
    files: tuple[Path, ...]  # sensitivity.csv, sensitivity.json, tornado.png


def sensitivity(
    settings: SensitivitySettings,
    out_dir: str | Path,
    *,
    workers: int = 0,
    on_record: Callable[[dict], None] | None = None,
) -> SensitivityResult:
    """Vary each sourced parameter across its range, then the strongest together.

    One at a time, each parameter at the low and the high end of its sourced range (the
    others at default) and the baseline, then the ``settings.combine`` strongest (largest
    change of the mean lattice speed) together at their slower ends; one record per trial
    in ``out_dir/trials`` as it finishes (called again, it resumes), ``on_record`` called
    with each. Writes ``sensitivity.csv``, ``sensitivity.json`` and ``tornado.png``.
    ``workers`` 0 runs in this process, N > 0 on a LocalCluster of N processes.

    Raises ParameterError (nothing run) for bad settings and
    :class:`~kilotwin.experiments.interrupt.Interrupted` on Ctrl-C.
    """
    from kilotwin.experiments.sensitivity import report, study

    settings.validate()
    if workers:
        import distributed  # noqa: F401  (a missing extra is named before anything runs)
    out = Path(out_dir)
    try:
        result = study.run_study(settings, out, workers, on_record=on_record)
    except KeyboardInterrupt:
        raise Interrupted(f"{len(study.load_records(out))} trials recorded in {out}") from None
    rows = report.write_report(result, settings, out)
    files = tuple(out / name for name in (report.CSV_FILE, report.JSON_FILE, report.TORNADO_FILE))
    return SensitivityResult(settings, result, rows, files)
