"""kilotwin's own Dask cluster starts quietly: Dask's notices (here: the dashboard's
port 8787 already in use) do not reach the user."""

import socket
import warnings

import pytest

from kilotwin.experiments.reproduce.runner import open_backend


def test_a_cluster_started_with_port_8787_taken_says_nothing(capfd):
    pytest.importorskip("distributed")
    taken = socket.socket()
    try:
        taken.bind(("", 8787))
    except OSError:
        pass  # already taken by someone else: the case under test all the same
    else:
        taken.listen()
    try:
        capfd.readouterr()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with open_backend(1) as backend:
                assert backend.workers == 1  # it started, one worker
        out, err = capfd.readouterr()
    finally:
        taken.close()
    said = out + err + "".join(str(w.message) for w in caught)
    assert "already in use" not in said and "8787" not in said, said
