"""The input table a host passes to ``fmpy.simulate_fmu``, every input of the FMU in it.

FMPy 0.3 prints ``Warning: missing input for variable "..."`` for each input absent
from the table it is given, start value or not (the FMU's inputs all have one:
``target`` 0, ``deform`` false, each duty override -1). :func:`input_signals` fills
every input the host does not drive with its start value, so a simulation is quiet
and runs as it would without them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kilotwin.models import checks

_DTYPES = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_}


def _start(variable: Any) -> Any:
    """The start value of a model-description variable as a number or bool."""
    text = variable.start
    if variable.type == "Boolean":
        return str(text).lower() in ("true", "1")
    if text is None:
        return 0
    return int(text) if variable.type == "Integer" else float(text)


def input_signals(
    fmu: str | Path | Any, time_s: Sequence[float], given: Mapping[str, Sequence] | None = None
) -> np.ndarray:
    """FMPy's structured input array: ``time`` = ``time_s``, the inputs in ``given`` (one
    value per time, by variable name) and every other input of ``fmu`` (a path or a
    model description read by FMPy) at its start value throughout.

    An input the FMU does not have is refused, with a suggestion.
    """
    from fmpy import read_model_description

    md = fmu if hasattr(fmu, "modelVariables") else read_model_description(str(fmu))
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    names = [v.name for v in inputs]
    given = dict(given or {})
    times = np.asarray(time_s, dtype=np.float64)
    problems = [
        f"input {name!r}: the FMU has no such input{checks.suggest(name, names)}"
        for name in given
        if name not in names
    ]
    problems += [
        f"input {name!r}: expected {len(times)} values (one per time), got {len(values)}"
        for name, values in given.items()
        if name in names and len(values) != len(times)
    ]
    checks.raise_if(problems, "input_signals")
    dtype = [("time", np.float64)] + [(v.name, _DTYPES[v.type]) for v in inputs]
    table = np.zeros(len(times), dtype=dtype)
    table["time"] = times
    for v in inputs:
        table[v.name] = given[v.name] if v.name in given else _start(v)
    return table
