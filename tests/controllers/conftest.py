"""C programs built by the controller tests go to one cache per test session."""

import pytest


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("KILOTWIN_CACHE", str(tmp_path_factory.getbasetemp() / "kilotwin-cache"))
