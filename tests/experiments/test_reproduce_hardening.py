"""Issue 17.3 and 17.9: reproduce checks its parameter file first, records no configuration
nothing ran under, writes run.json whole, names a corrupt one and removes a killed
writer's temporary files."""

import json
from pathlib import Path

import pytest

from kilotwin import cli
from kilotwin.experiments.reproduce import results, runner
from kilotwin.experiments.reproduce.trials import Settings, plan
from kilotwin.models.checks import ParameterError


def test_a_bad_params_file_is_refused_before_anything_with_all_its_problems(tmp_path, capsys):
    params = tmp_path / "bad.toml"
    params.write_text("alpha_deg = -3\nreset_period_ticks = 0\nnot_a_field = 1\n")
    out = tmp_path / "out"
    argv = ["reproduce", "straight", "--sizes", "2", "--trials", "1", "--workers", "0"]
    assert cli.main([*argv, "--params", str(params), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    for field in ("alpha_deg", "reset_period_ticks", "not_a_field"):
        assert f"params_file: {field}" in err, field
    assert not out.exists()  # no folder, so no recorded hash of the bad file


def test_a_configuration_whose_trials_all_raised_is_not_recorded(tmp_path):
    settings = Settings("straight", duration_s=1.0)
    specs = plan(settings, [(1, 1)], 2)

    def broken(spec, settings):
        raise RuntimeError("every trial raises")

    summary = runner.reproduce(
        settings, specs, tmp_path, runner.SerialBackend(), progress=False, fn=broken
    )
    assert len(summary.errors) == 2 and summary.ran == 0
    assert not (tmp_path / runner.RUN_FILE).exists()
    other = Settings("straight", duration_s=2.0)  # e.g. the fixed inputs: not refused
    summary = runner.reproduce(other, plan(other, [(1, 1)], 1), tmp_path, runner.SerialBackend())
    assert summary.ran == 1 and (tmp_path / runner.RUN_FILE).exists()


def test_a_corrupt_run_file_is_named_and_stale_temporaries_are_removed(tmp_path):
    settings = Settings("straight", duration_s=1.0)
    (tmp_path / runner.RUN_FILE).write_text('{"settings": {"experi')
    with pytest.raises(ParameterError, match="run.json: not readable JSON"):
        runner.check_run_file(tmp_path, settings)
    (tmp_path / runner.RUN_FILE).unlink()
    trials = tmp_path / results.TRIALS_DIR
    trials.mkdir()
    left = [tmp_path / ".results.parquet.abc.tmp", trials / ".straight-1x1-000.json.x.tmp"]
    for path in left:
        path.write_text("half a file")
    runner.reproduce(settings, plan(settings, [(1, 1)], 1), tmp_path, runner.SerialBackend())
    assert not any(p.exists() for p in left)
    assert json.loads((tmp_path / runner.RUN_FILE).read_text())["settings"]["duration_s"] == 1.0
    assert not list(tmp_path.glob(".*.tmp"))


VOLATILE = ("wall_s", "real_time_factor", "finished_utc", "worker")  # when and where, not what
BLINK = Path(__file__).parents[2] / "examples" / "kilobot" / "blink_forward.c"


def _table(folder):
    rows = results.read_table(folder / results.TABLE)
    return [{k: v for k, v in row.items() if k not in VOLATILE} for row in rows]


@pytest.mark.slow
def test_kill_9_at_five_points_then_rerun_loses_nothing_and_repeats_nothing(tmp_path, killed_runs):
    """Issue 24.4: reproduce of a C program killed at five points the code reaches (a
    trial started with its program's temporary folder, a record saved before the table, a
    trajectory written without its record, a temporary file before its rename, a trial
    returned and not saved), then the same command: every trial recorded exactly once, no
    stale lock, temporary file or folder, the table equal to an uninterrupted run's."""
    argv = ["reproduce", "straight", "--sizes", "2", "--trials", "6", "--duration", "2"]
    argv += ["--workers", "0", "--quiet", "--program", str(BLINK), "--out"]
    out, reference = tmp_path / "killed", tmp_path / "reference"
    points = [
        "reproduce.trial-started:1",
        "reproduce.trial-saved:2",
        "reproduce.half-saved:1",
        "atomic-write.before-replace:2",
        "reproduce.trial-returned:1",
    ]
    killed_runs.kill_then_finish([*argv, str(out)], points)
    saved = killed_runs.passes("reproduce.trial-saved")
    keys = [f"straight-2x2-{k:03d}" for k in range(6)]
    assert sorted(saved) == keys and set(saved.values()) == {1}  # none lost, none twice
    assert killed_runs.passes("reproduce.trial-started")[keys[0]] == 2  # lost in flight: again
    assert killed_runs.leftovers() == []  # kilotwin-program-* and -params-* folders included
    killed_runs.assert_unlocked(out / runner.LOCK_FILE)
    killed_runs.assert_no_temporaries(out)
    assert killed_runs.run([*argv, str(reference)], trace=False).returncode == 0
    assert _table(out) == _table(reference)
    assert len(_table(out)) == 6


EXITS = (
    "#include <kilolib.h>\n#include <stdlib.h>\nvoid setup(void) {}\n"
    "void loop(void) { if (kilo_uid == 2 && kilo_ticks == 20) exit(7); }\n"
    "int main(void) { kilo_init(); kilo_start(setup, loop); }\n"
)


@pytest.mark.parametrize("workers", [0, pytest.param(2, marks=pytest.mark.slow)])
def test_a_program_that_calls_exit_is_a_crashed_record_not_a_dead_batch(
    tmp_path, killed_runs, workers
):
    """Issue 24.3: exit(7) in a module's program ended a --workers 0 batch with no record
    and killed --workers 2 workers, leaking their temporary folders."""
    program = tmp_path / "leave.c"
    program.write_text(EXITS)
    out = tmp_path / "out"
    argv = ["reproduce", "straight", "--sizes", "2", "--trials", "3", "--duration", "2"]
    argv += ["--workers", str(workers), "--quiet", "--program", str(program), "--out", str(out)]
    done = killed_runs.run(argv, trace=False)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = results.read_table(out / results.TABLE)
    assert [r["status"] for r in rows] == ["program-crashed"] * 3
    assert all(f"module 2: program {program} called exit(7) at t = " in r["message"] for r in rows)
    assert not [p for p in killed_runs.leftovers() if p.startswith("kilotwin-")]


@pytest.mark.slow
def test_kill_9_of_a_client_with_dask_workers_leaves_no_program_folder(tmp_path, killed_runs):
    """The workers of a LocalCluster die with a client killed by kill -9, leaving the
    temporary folders of the trials they ran; the rerun removes them (their processes
    gone) and runs only what is missing."""
    argv = ["reproduce", "straight", "--sizes", "2", "--trials", "6", "--duration", "2"]
    argv += ["--workers", "2", "--quiet", "--program", str(BLINK), "--out", str(tmp_path / "o")]
    killed_runs.kill_then_finish(argv, ["reproduce.trial-saved:2"])
    saved = killed_runs.passes("reproduce.trial-saved")
    assert len(saved) == 6 and set(saved.values()) == {1}
    assert not [p for p in killed_runs.leftovers() if p.startswith("kilotwin-")]
    killed_runs.assert_unlocked(tmp_path / "o" / runner.LOCK_FILE)


def test_a_batch_removes_folders_whose_process_died_while_it_ran(tmp_path, monkeypatch):
    """A killed batch's workers outlive their client for a moment: the folders of one still
    alive at this batch's first scan go at its end (the kill -9 test's race, made sure)."""
    import subprocess
    import tempfile

    from kilotwin.controllers import c_source

    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    worker = subprocess.Popen(["sleep", "30"])  # a killed batch's worker, still alive
    orphan = root / f"kilotwin-program-{worker.pid}-left"
    orphan.mkdir()
    assert c_source.remove_orphaned_tempdirs() == []  # alive: kept
    worker.kill()  # it dies while the next batch runs
    worker.wait()
    argv = ["reproduce", "straight", "--sizes", "1", "--trials", "1", "--duration", "1"]
    assert cli.main([*argv, "--workers", "0", "--quiet", "--out", str(tmp_path / "o")]) == 0
    assert not orphan.exists()
