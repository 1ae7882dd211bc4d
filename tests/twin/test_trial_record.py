"""The trajectory record is built once: what run() returns is what trajectory.npz holds."""

import numpy as np

from kilotwin.twin import recorder as recorder_module
from kilotwin.twin.recorder import FINAL, Recorder
from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin


def test_run_returns_the_arrays_it_wrote_built_once(tmp_path, monkeypatch):
    built = []
    real = recorder_module.rows_to_arrays
    monkeypatch.setattr(
        recorder_module, "rows_to_arrays", lambda rows, n: built.append(len(rows)) or real(rows, n)
    )
    result = run(builtin("straight", 2, 2).replace(duration_s=2.0), tmp_path)
    assert len(built) == 1  # close() wrote them, run() handed the same out
    with np.load(tmp_path / FINAL) as saved:
        assert sorted(saved.files) == sorted(result.trajectory)
        for key in saved.files:
            np.testing.assert_array_equal(saved[key], result.trajectory[key])


def test_a_sample_after_the_arrays_were_built_is_in_the_next_ones():
    rec = Recorder(2)
    xy, heading = np.zeros((2, 2)), np.zeros(2)
    rec.sample(0.0, xy, heading)
    first = rec.arrays()
    first["t_s"] = None  # a caller's own dict: the recorder's stays whole
    assert rec.arrays()["t_s"].tolist() == [0.0]
    rec.sample(0.5, xy + 1.0, heading)
    again = rec.arrays()
    assert again["t_s"].tolist() == [0.0, 0.5] and again["x_m"][1].tolist() == [1.0, 1.0]
