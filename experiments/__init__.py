"""Workflows built on the twin: reproduce the source's experiments, tune, and the studies.

The four workflows a Python user calls, each taking one settings dataclass (with
``problems()``) and a results folder, as ``kilotwin reproduce|tune|sensitivity|
compare-levels`` do (the command line only parses, calls one of these and prints)::

    from kilotwin.experiments import reproduce, reproduce_settings
    result = reproduce(reproduce_settings("straight"), "runs/quick", sizes=[(1, 1)], trials=1)

``reproduce`` (:func:`kilotwin.experiments.reproduce.workflow.reproduce`), ``tune``
(:mod:`kilotwin.experiments.tuning.workflow`), ``sensitivity``
(:mod:`kilotwin.experiments.sensitivity.workflow`) and ``compare_levels``
(:func:`kilotwin.experiments.compare_levels.compare_levels`) load on first use, so
importing this package loads neither Dask, Optuna nor CasADi (docs/python-api.md).

Three of those names are also subpackages (``reproduce/``, ``sensitivity/``) or a module
(``compare_levels.py``): ``kilotwin.experiments.reproduce`` stays the function after the
subpackage is imported; import the parts with ``from kilotwin.experiments.reproduce
import runner`` (which reads ``sys.modules``), not ``import kilotwin.experiments.
reproduce.runner as runner`` (which walks the attributes).
"""

from __future__ import annotations

import importlib
import sys
import types

# name -> the module that defines it (imported on first use: Dask, Optuna and CasADi load
# only when a workflow runs)
PUBLIC: dict[str, str] = {
    "reproduce": "kilotwin.experiments.reproduce.workflow",
    "reproduce_settings": "kilotwin.experiments.reproduce.workflow",
    "ReproduceResult": "kilotwin.experiments.reproduce.workflow",
    "tune": "kilotwin.experiments.tuning.workflow",
    "TuneSettings": "kilotwin.experiments.tuning.workflow",
    "TuneResult": "kilotwin.experiments.tuning.workflow",
    "sensitivity": "kilotwin.experiments.sensitivity.workflow",
    "SensitivitySettings": "kilotwin.experiments.sensitivity.study",
    "SensitivityResult": "kilotwin.experiments.sensitivity.workflow",
    "compare_levels": "kilotwin.experiments.compare_levels",
    "CompareConfig": "kilotwin.experiments.compare_levels",
    "Interrupted": "kilotwin.experiments.interrupt",
}
__all__ = sorted(PUBLIC)


def __getattr__(name: str):
    if name not in PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(PUBLIC[name]), name)
    globals()[name] = value  # found directly next time
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *PUBLIC})


class _Package(types.ModuleType):
    """This package, whose workflow names are not overwritten by the subpackage of the same
    name when that is imported (the import system sets the child on its parent)."""

    def __setattr__(self, name: str, value: object) -> None:
        if name in PUBLIC and isinstance(value, types.ModuleType):
            return  # the subpackage stays in sys.modules; the name stays the workflow
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
