"""MJCF models of the Kilobot and the builder of r x c soft-robot lattices."""

from kilotwin.models.fidelity import FIDELITIES, Fidelity, get_fidelity
from kilotwin.models.kilobot import KilobotParams, module_spec
from kilotwin.models.lattice import LatticeLayout, build_lattice, compile_model

__all__ = [
    "FIDELITIES",
    "Fidelity",
    "KilobotParams",
    "LatticeLayout",
    "build_lattice",
    "compile_model",
    "get_fidelity",
    "module_spec",
]
