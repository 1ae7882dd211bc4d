"""Suite-wide settings: hypothesis runs the same examples every time, without a deadline.

Derandomised, a property test fails on every run or on none (same seed, same result), and
without a deadline a loaded machine cannot fail it: speed targets live in bench/.
"""

import pytest
from hypothesis import settings

settings.register_profile("kilotwin", deadline=None, derandomize=True, database=None)
settings.load_profile("kilotwin")


@pytest.fixture
def model_compiles(monkeypatch):
    """The XML lengths of every MuJoCo compile from here on, with an empty model cache
    (models/lattice.py keeps one compiled model per XML text)."""
    import mujoco

    from kilotwin.models import lattice

    calls = []
    real = mujoco.MjModel.from_xml_string

    def counting(xml, *args, **kwargs):
        calls.append(len(xml))
        return real(xml, *args, **kwargs)

    monkeypatch.setattr(lattice.mujoco.MjModel, "from_xml_string", counting)
    monkeypatch.setattr(lattice, "_MODELS", type(lattice._MODELS)())
    return calls
