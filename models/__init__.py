"""MJCF models of the Kilobot and the builder of r x c soft-robot lattices.

Names are imported lazily so that light modules (``kilotwin.models.checks``)
can be used without loading MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "FIDELITIES": "fidelity",
    "Fidelity": "fidelity",
    "get_fidelity": "fidelity",
    "KilobotParams": "kilobot",
    "module_spec": "kilobot",
    "LatticeLayout": "lattice",
    "build_lattice": "lattice",
    "compile_model": "lattice",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"kilotwin.models.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'kilotwin.models' has no attribute {name!r}")
