"""The keyword parameters of a controller without a parameter class, from its signature.

A user's class ``Pulse(drive_s=2.0, pause_s=2.0)`` takes ``drive_s`` and ``pause_s``:
a scenario's ``controller_params`` and a ``--params`` file (flat TOML or JSON) are
checked against the constructor's own signature (names, with "did you mean", and the
type of each default) before anything is built.
"""

from __future__ import annotations

import inspect
import json
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kilotwin.models import checks

_NO_DEFAULT = inspect.Parameter.empty


@dataclass(frozen=True)
class KeywordParams:
    """What a constructor takes by keyword: names, defaults, and whether ``**kwargs``."""

    names: tuple[str, ...]
    defaults: Mapping[str, Any]  # name -> default, for those that have one
    any_name: bool = False  # the constructor takes **kwargs: every name is accepted

    @classmethod
    def of(cls, factory: Callable[..., Any], declared: tuple[str, ...] = ()) -> KeywordParams:
        """From ``declared`` names (``ControllerInfo.param_names``) where given, else from
        the factory's signature (a class: its ``__init__`` without ``self``)."""
        if declared:
            return cls(tuple(declared), {})
        try:
            signature = inspect.signature(factory)
        except (TypeError, ValueError):  # a builtin without a signature: accept anything
            return cls((), {}, any_name=True)
        names, defaults, any_name = [], {}, False
        for p in signature.parameters.values():
            if p.kind is p.VAR_KEYWORD:
                any_name = True
            elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
                names.append(p.name)
                if p.default is not _NO_DEFAULT:
                    defaults[p.name] = p.default
        return cls(tuple(names), defaults, any_name)

    def problems(self, values: Mapping[str, Any], where: str, controller: str) -> list[str]:
        """Names the constructor does not take (with a suggestion) and values whose type
        differs from the default's (an int for a float default is fine)."""
        probs = []
        takes = ", ".join(self.names) or "no parameters"
        for name in sorted(values):
            if name not in self.names and not self.any_name:
                probs.append(
                    f"{where}: controller {controller!r} takes {takes}, got {name!r}"
                    f"{checks.suggest(name, self.names)}"
                )
                continue
            default = self.defaults.get(name)
            if default is None or _fits(values[name], default):
                continue
            probs.append(
                f"{where}.{name}: expected {type(default).__name__} like the default "
                f"{default!r}, got {values[name]!r}"
            )
        return probs

    def values_from_file(self, path: str | Path, controller: str) -> dict[str, Any]:
        """The keywords a flat TOML or JSON file sets, checked against the constructor."""
        values = read_flat_file(path, "params_file")
        checks.raise_if(self.problems(values, f"params_file {path}", controller), "params_file")
        return values


def _fits(value: Any, default: Any) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return type(value) is type(default)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, (int, str)):
        return type(value) is type(default)
    return True  # a default of another kind (a tuple, an object): the constructor checks


def read_flat_file(path: str | Path, context: str) -> dict[str, Any]:
    """A flat TOML or JSON object (key = value), or one ParameterError naming the file."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise checks.ParameterError(
            [f"{path}: unknown file type {suffix!r}; use .toml or .json"], context
        )
    try:
        text = path.read_text()
        values = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError) as err:
        reason = err.strerror if isinstance(err, OSError) else str(err)
        raise checks.ParameterError([f"{path}: not readable: {reason}"], context) from err
    if not isinstance(values, dict):
        raise checks.ParameterError([f"{path}: expected a JSON object"], context)
    return dict(values)
