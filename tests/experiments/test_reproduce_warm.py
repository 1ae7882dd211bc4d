"""Warm workers: a trial built once per worker before its first task, its model kept."""

import numpy as np

from kilotwin.experiments.reproduce import runner
from kilotwin.experiments.reproduce.trials import Settings, plan
from kilotwin.models import lattice


def test_a_warm_worker_compiles_nothing_for_its_trials_and_their_bits_do_not_move(
    monkeypatch, model_compiles
):
    settings = Settings("straight", duration_s=3.0)
    specs = plan(settings, [(2, 2)], 2)
    cold = runner.run_trial(specs[1], settings)  # its own compile (whatever the cache held)
    calls = model_compiles
    lattice._MODELS.clear()  # a fresh worker: nothing compiled yet
    calls.clear()
    assert runner.warm_worker(specs[0], settings) is True
    assert len(calls) == 1  # the warm-up compiled the 2x2 model, now kept
    warm = [runner.run_trial(spec, settings) for spec in specs]
    assert len(calls) == 1  # both trials of that size reused it
    for key in ("t_s", "x_m", "y_m", "heading_rad"):
        np.testing.assert_array_equal(warm[1].trajectory[key], cold.trajectory[key])
    assert {
        k: v
        for k, v in warm[1].record.items()
        if k not in ("wall_s", "real_time_factor", "finished_utc", "worker")
    } == {
        k: v
        for k, v in cold.record.items()
        if k not in ("wall_s", "real_time_factor", "finished_utc", "worker")
    }


def test_a_trial_that_cannot_be_built_leaves_its_error_to_its_own_task(monkeypatch):
    settings = Settings("straight", duration_s=1.0)
    spec = plan(settings, [(1, 1)], 1)[0]

    def broken(*args, **kwargs):
        raise RuntimeError("no model")

    monkeypatch.setattr("kilotwin.twin.trial.Trial", broken)
    assert runner.warm_worker(spec, settings) is False


class _WarmingSerial(runner.SerialBackend):
    def __init__(self):
        self.warmed = []

    def warm(self, spec, settings):
        self.warmed.append(spec.key)
        return {"local": runner.warm_worker(spec, settings)}


def test_reproduce_warms_a_cluster_with_its_first_trial_and_only_when_there_is_one(tmp_path):
    settings = Settings("straight", duration_s=1.0)
    specs = plan(settings, [(1, 1), (2, 2)], 1)
    backend = _WarmingSerial()
    summary = runner.reproduce(settings, specs, tmp_path, backend, progress=False)
    assert summary.ran == 2 and backend.warmed == [specs[0].key]
    summary = runner.reproduce(settings, specs, tmp_path, backend, progress=False)
    assert summary.ran == 0 and backend.warmed == [specs[0].key]  # resumed: nothing to warm
