"""The experiments' trial plans: protocol defaults, trial keys and per-trial seeds.

A trial's seed is a hash of the base seed and its key (experiment, size, trial index),
never of its position in a list, so adding trials or sizes leaves existing ones unchanged.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from kilotwin.models import checks

if TYPE_CHECKING:  # the scenario module pulls in MuJoCo; the command line must start fast
    from kilotwin.twin.scenario import Scenario


@dataclass(frozen=True)
class Protocol:
    """One experiment of spec 3: its built-in scenario, default sizes and trial count."""

    name: str
    sizes: tuple[tuple[int, int], ...]
    trials: int
    description: str
    scenario: Callable[[int, int], Scenario]


def _builtin(name: str) -> Callable[[int, int], Scenario]:
    def make(rows: int, cols: int) -> Scenario:
        from kilotwin.twin.scenario import builtin

        return builtin(name, rows, cols)

    return make


PROTOCOLS: dict[str, Protocol] = {
    "straight": Protocol(
        "straight",
        tuple((n, n) for n in range(1, 8)),
        10,
        "spec 3.1: straight motion by size, no ARK feedback",
        _builtin("straight"),
    ),
    "circle": Protocol(
        "circle",
        ((3, 3),),
        5,
        "spec 3.2: following a 70 cm circle with the ARK bit",
        _builtin("circle"),
    ),
    "deform": Protocol(
        "deform",
        ((4, 4),),
        11,
        "spec 3.3: shrink at x = 60 cm, restore at x = 140 cm, along a line",
        _builtin("deform"),
    ),
}


@dataclass(frozen=True)
class Settings:
    """What every trial of a reproduction shares; None means the protocol's own value."""

    experiment: str
    fidelity: str = "planar"
    controller: str | None = None
    params_file: str | None = None
    params_text: str | None = field(default=None, compare=False, repr=False)
    duration_s: float | None = None
    base_seed: int = 0

    def problems(self) -> list[str]:
        probs = []
        if self.experiment not in PROTOCOLS:
            probs.append(
                f"experiment: unknown {self.experiment!r}"
                f"{checks.suggest(self.experiment, PROTOCOLS)}; known: {', '.join(PROTOCOLS)}"
            )
        if not isinstance(self.base_seed, int) or self.base_seed < 0:
            probs.append(f"base_seed: expected an integer >= 0, got {self.base_seed!r}")
        if self.duration_s is not None:
            probs += checks.positive({"duration_s": self.duration_s})
        return probs

    def validate(self) -> Settings:
        checks.raise_if(self.problems(), "reproduce settings")
        return self

    @property
    def protocol(self) -> Protocol:
        return PROTOCOLS[self.experiment]

    def fingerprint(self) -> dict:
        """The settings that change results (a results folder holds one fingerprint)."""
        digest = (
            hashlib.sha256(self.params_text.encode()).hexdigest()[:16]
            if self.params_text is not None
            else None
        )
        return {
            "experiment": self.experiment,
            "fidelity": self.fidelity,
            "controller": self.controller,
            "params_sha256": digest,
            "duration_s": self.duration_s,
            "base_seed": self.base_seed,
        }


@dataclass(frozen=True)
class TrialSpec:
    """One trial: experiment, lattice size, index within its size, and its derived seed."""

    experiment: str
    rows: int
    cols: int
    index: int
    seed: int

    @property
    def key(self) -> str:
        return trial_key(self.experiment, self.rows, self.cols, self.index)

    @property
    def size(self) -> str:
        return f"{self.rows}x{self.cols}"


def trial_key(experiment: str, rows: int, cols: int, index: int) -> str:
    """Stable name of a trial, also its file name: ``straight-3x3-004``."""
    return f"{experiment}-{rows}x{cols}-{index:03d}"


def trial_seed(base_seed: int, experiment: str, rows: int, cols: int, index: int) -> int:
    """63-bit seed from a SHA-256 of the base seed and the trial key (order independent)."""
    text = f"{base_seed}/{trial_key(experiment, rows, cols, index)}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") >> 1


def plan(
    settings: Settings,
    sizes: Sequence[tuple[int, int]] | None = None,
    trials: int | None = None,
) -> list[TrialSpec]:
    """Every trial of the reproduction, largest robots first (they take longest)."""
    proto = settings.protocol
    sizes = proto.sizes if sizes is None else tuple(sizes)
    trials = proto.trials if trials is None else trials
    specs = [
        TrialSpec(
            settings.experiment,
            r,
            c,
            k,
            trial_seed(settings.base_seed, settings.experiment, r, c, k),
        )
        for r, c in sizes
        for k in range(trials)
    ]
    return sorted(specs, key=lambda s: (-s.rows * s.cols, s.key))


def scenario_for(spec: TrialSpec, settings: Settings, params_file: str | None = None) -> Scenario:
    """The validated scenario of one trial (``params_file``: where the parameters lie here)."""
    base = PROTOCOLS[spec.experiment].scenario(spec.rows, spec.cols)
    changes = {
        "fidelity": settings.fidelity,
        "controller": settings.controller,
        "params_file": params_file or settings.params_file,
        "duration_s": settings.duration_s,
    }
    changes = {k: v for k, v in changes.items() if v is not None}
    return base.replace(seed=spec.seed, **changes).validate()


_RANGE = re.compile(r"^(\d+)-(\d+)$")


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """'1-7', '3', '2,4,6' or '2x3' (comma separated) -> [(rows, cols), ...] in order."""
    from kilotwin.models.lattice import layout_problems

    out: list[tuple[int, int]] = []
    problems: list[str] = []
    for token in (t.strip().lower() for t in text.split(",")):
        match = _RANGE.match(token)
        try:
            if match:
                lo, hi = int(match[1]), int(match[2])
                if lo > hi:
                    problems.append(f"sizes: empty range {token!r}")
                dims = [(n, n) for n in range(lo, hi + 1)]
            elif "x" in token:
                r, c = (int(p) for p in token.split("x"))
                dims = [(r, c)]
            else:
                dims = [(int(token), int(token))]
        except ValueError:
            problems.append(f"sizes: expected N, N-M or RxC, got {token!r}")
            continue
        for r, c in dims:
            problems += [f"sizes: {r}x{c}: {p}" for p in layout_problems(r, c)]
            if (r, c) not in out:
                out.append((r, c))
    if not out and not problems:
        problems.append("sizes: none given")
    checks.raise_if(problems, "sizes")
    return out
