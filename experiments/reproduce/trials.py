"""The experiments' trial plans: protocol defaults, trial keys and per-trial seeds.

A trial's seed is a hash of the base seed and its key (experiment, size, variant if the
protocol has variants, trial index), never of its position in a list, so adding trials,
sizes or variants leaves existing ones unchanged. The protocols of spec 3 have no variants
(keys ``straight-3x3-004``); ``faults`` and ``stiffness`` vary one thing besides the size
(keys ``faults-7x7-rule-m2-004``, ``stiffness-4x4-k0.6-004``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from kilotwin.controllers.c_source import DEFINE_NEEDS_PROGRAM, ProgramSource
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
    variants: tuple[str, ...] = ()  # default variants; () = a protocol without variants
    vary: Callable[[Scenario, str, int], Scenario] | None = None  # (base, variant, pair seed)
    variant_problem: Callable[[str], str | None] | None = None  # why a variant name is bad
    variant_order: Callable[[str], tuple] | None = None  # table and figure order
    sets_controller: bool = False  # the variant chooses the controller (no --controller)

    def check_variants(self, variants: Sequence[str]) -> list[str]:
        if not self.variants:
            return [f"variants: {self.name} has none"] if variants else []
        probs = [self.variant_problem(v) for v in variants] if self.variant_problem else []
        return [f"variants: {p}" for p in probs if p]

    def sort_variants(self, variants: Sequence[str]) -> list[str]:
        return sorted(set(variants), key=self.variant_order or (lambda v: (v,)))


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


# --- beyond the source: module faults and link stiffness ---------------------------------

FAULT_CONTROLLERS = ("rule", "rule-leaderless")
FAULT_KINDS = {"m": "motors", "i": "ir"}  # m: motors off; i: IR off (neither sends nor hears)
_FAULT_VARIANT = re.compile(r"^(rule|rule-leaderless)-([mi])(\d+)$")


def parse_fault_variant(variant: str) -> tuple[str, str, int]:
    """``rule-leaderless-m2`` -> ("rule-leaderless", "motors", 2)."""
    match = _FAULT_VARIANT.match(variant)
    if match is None:
        raise ValueError(variant)
    return match[1], FAULT_KINDS[match[2]], int(match[3])


def _fault_problem(variant: str) -> str | None:
    try:
        parse_fault_variant(variant)
    except ValueError:
        return (
            f"expected CONTROLLER-mN or CONTROLLER-iN (CONTROLLER: {', '.join(FAULT_CONTROLLERS)};"
            f" m: motors off, i: IR off; N failed modules), got {variant!r}"
        )
    return None


def _fault_order(variant: str) -> tuple:
    controller, kind, n = parse_fault_variant(variant)
    return (kind != "motors", FAULT_CONTROLLERS.index(controller), n)


def failed_modules(n_modules: int, n_failed: int, pair_seed: int) -> tuple[int, ...]:
    """Which modules fail: P1 (the front corner, the leader of ``rule``) whenever
    ``n_failed`` >= 1, the others a seeded draw from 2..n_modules. The draw depends only on
    the pair seed (base seed, size, trial index), so a trial index fails the same modules
    under both controllers, and the set for n is contained in the set for n + 1."""
    import numpy as np

    if not 0 <= n_failed <= n_modules:
        raise checks.ParameterError(
            [f"variants: {n_failed} failed modules in a robot of {n_modules}"], "faults"
        )
    if n_failed == 0:
        return ()
    others = np.random.default_rng(pair_seed).permutation(np.arange(2, n_modules + 1))
    return tuple(sorted([1, *(int(m) for m in others[: n_failed - 1])]))


def _faults_scenario(rows: int, cols: int) -> Scenario:
    from kilotwin.twin.scenario import PathConfig, builtin

    base = builtin("straight", rows, cols)
    line = PathConfig(kind="line", point_m=(0.0, 1.0), direction_deg=0.0)
    return base.replace(name="faults", overhead=dataclasses.replace(base.overhead, path=line))


def _faults_vary(base: Scenario, variant: str, pair_seed: int) -> Scenario:
    """The controller, its ARK feedback (``rule``: P1; ``rule-leaderless``: every module) and
    the failed modules (from t = 0) of one variant."""
    from kilotwin.twin.scenario import FaultConfig

    controller, kind, n = parse_fault_variant(variant)
    modules = failed_modules(base.lattice.rows * base.lattice.cols, n, pair_seed)
    faults = tuple(
        FaultConfig(module=m, motors_off=kind == "motors", ir_off=kind == "ir") for m in modules
    )
    feedback = "front" if controller == "rule" else "all"
    overhead = dataclasses.replace(base.overhead, feedback_to=feedback)
    return base.replace(controller=controller, overhead=overhead, faults=faults)


WELD = "weld"
STIFFNESSES_N_PER_M = (0.06, 0.2, 0.6, 2.0, 6.0, 20.0)


def stiffness_variant(k_n_per_m: float) -> str:
    return f"k{k_n_per_m:g}"


def parse_stiffness_variant(variant: str) -> float | None:
    """``k0.6`` -> 0.6 N/m; ``weld`` (rigid links) -> None."""
    if variant == WELD:
        return None
    if not variant.startswith("k"):
        raise ValueError(variant)
    k = float(variant[1:])
    if not (math.isfinite(k) and k > 0) or variant != stiffness_variant(k):
        raise ValueError(variant)
    return k


def _stiffness_problem(variant: str) -> str | None:
    try:
        parse_stiffness_variant(variant)
    except ValueError:
        return f"expected kK (K > 0 in N/m, written as %g: k0.6, k20) or weld, got {variant!r}"
    return None


def _stiffness_order(variant: str) -> tuple:
    k = parse_stiffness_variant(variant)
    return (math.inf if k is None else k,)


def _stiffness_scenario(rows: int, cols: int) -> Scenario:
    from kilotwin.twin.scenario import builtin

    return builtin("straight", rows, cols).replace(name="stiffness")


def _stiffness_vary(base: Scenario, variant: str, pair_seed: int) -> Scenario:
    k = parse_stiffness_variant(variant)
    if k is None:
        lattice = dataclasses.replace(base.lattice, links="weld")
    else:
        lattice = dataclasses.replace(base.lattice, links="spring", stiffness_n_per_m=k)
    return base.replace(lattice=lattice)


PROTOCOLS["faults"] = Protocol(
    "faults",
    ((7, 7),),
    5,
    "beyond the source: straight motion along the line y = 1 m with 0 - 5 failed modules, "
    "rule (ARK bit to P1) vs rule-leaderless (ARK bit to every module)",
    _faults_scenario,
    variants=tuple(f"{c}-m{n}" for c in FAULT_CONTROLLERS for n in range(6)),
    vary=_faults_vary,
    variant_problem=_fault_problem,
    variant_order=_fault_order,
    sets_controller=True,
)
PROTOCOLS["stiffness"] = Protocol(
    "stiffness",
    ((4, 4),),
    5,
    "beyond the source: straight motion (spec 3.1, no ARK feedback) over the tendon spring "
    "stiffness, from very soft to rigid (welded) links",
    _stiffness_scenario,
    variants=(*(stiffness_variant(k) for k in STIFFNESSES_N_PER_M), WELD),
    vary=_stiffness_vary,
    variant_problem=_stiffness_problem,
    variant_order=_stiffness_order,
)


@dataclass(frozen=True)
class Settings:
    """What every trial of a reproduction shares; None means the protocol's own value."""

    experiment: str
    fidelity: str | None = "planar"  # None: the scenario file's own
    controller: str | None = None
    params_file: str | None = None
    params_text: str | None = field(default=None, compare=False, repr=False)
    duration_s: float | None = None
    base_seed: int = 0
    # A Kilobot C program run in every module (controller "program"): one object with its
    # text and its folder's headers, as it travels to the workers.
    program: ProgramSource | None = None
    program_cflags: tuple[str, ...] = ()  # --define NAME=VALUE: -DNAME=VALUE in its build
    # A user's scenario file instead of a protocol: its path (for the report) and its text
    # (what the workers parse), as for the parameter file.
    scenario_file: str | None = None
    scenario_text: str | None = field(default=None, compare=False, repr=False)
    # --set KEY=V1,V2,...: one value sets the key in every trial; several make the sweep.
    sets: tuple[tuple[str, tuple[str, ...]], ...] = ()

    def problems(self) -> list[str]:
        probs = []
        sweeps = [key for key, values in self.sets if len(values) > 1]
        if len(sweeps) > 1:
            probs.append(f"set: only one key may take several values, got {', '.join(sweeps)}")
        if self.scenario_text is not None:
            try:
                self.protocol.scenario(*self.protocol.sizes[0]).validate()
            except checks.ParameterError as err:
                probs += list(err.problems)
            return probs
        if sweeps and self.experiment in PROTOCOLS and PROTOCOLS[self.experiment].variants:
            probs.append(f"set: {self.experiment} has variants of its own; sweep with --variants")
        if self.experiment not in PROTOCOLS:
            probs.append(
                f"experiment: unknown {self.experiment!r}"
                f"{checks.suggest(self.experiment, PROTOCOLS)}; known: {', '.join(PROTOCOLS)}"
            )
        probs += checks.seed({"base_seed": self.base_seed})
        if self.duration_s is not None:
            probs += checks.positive({"duration_s": self.duration_s})
        if self.experiment in PROTOCOLS and self.protocol.sets_controller and self.controller:
            probs.append(
                f"controller: {self.experiment} sets the controller per variant; "
                "choose it with --variants"
            )
        if self.program is not None:
            if self.controller or self.params_file:
                probs.append("program: runs instead of a controller (no controller, params)")
            if self.experiment in PROTOCOLS and self.protocol.sets_controller:
                probs.append(f"program: {self.experiment} sets the controller per variant")
        return probs

    def validate(self) -> Settings:
        checks.raise_if(self.problems(), "reproduce settings")
        return self

    @property
    def protocol(self) -> Protocol:
        """The protocol, the user's scenario file as one, with the --set sweep as variants."""
        proto = PROTOCOLS[self.experiment] if self.scenario_text is None else _file_protocol(self)
        sweeps = [(key, values) for key, values in self.sets if len(values) > 1]
        return _with_sweep(proto, *sweeps[0]) if sweeps and not proto.variants else proto

    @property
    def swept(self) -> bool:
        """Whether the variants are a --set sweep (figures and tables by its values)."""
        return any(len(values) > 1 for _, values in self.sets)

    @property
    def builtin(self) -> bool:
        """A protocol of this module, without a sweep (it has its own figures and tables)."""
        return self.scenario_text is None and not self.swept

    def fingerprint(self) -> dict:
        """The settings that change results (a results folder holds one fingerprint)."""
        digest = (
            hashlib.sha256(self.params_text.encode()).hexdigest()[:16]
            if self.params_text is not None
            else None
        )
        source = self.program
        # only with a program: folders written before it keep their fingerprint
        program = {"program_sha256": source.sha256} if source is not None else {}
        if self.program_cflags:  # only when given, as the program's
            program["program_cflags"] = list(self.program_cflags)
        out = {
            "experiment": self.experiment,
            "fidelity": self.fidelity,
            "controller": self.controller,
            "params_sha256": digest,
            **program,
            "duration_s": self.duration_s,
            "base_seed": self.base_seed,
        }
        if self.scenario_text is not None:  # only when used: older folders resume as before
            out["scenario_sha256"] = hashlib.sha256(self.scenario_text.encode()).hexdigest()[:16]
        if self.sets:
            out["set"] = [f"{key}={','.join(values)}" for key, values in self.sets]
        return out


@dataclass(frozen=True)
class TrialSpec:
    """One trial: experiment, lattice size, index within its size and variant, its seed."""

    experiment: str
    rows: int
    cols: int
    index: int
    seed: int
    variant: str = ""  # "" for a protocol without variants

    @property
    def key(self) -> str:
        return trial_key(self.experiment, self.rows, self.cols, self.index, self.variant)

    @property
    def size(self) -> str:
        return f"{self.rows}x{self.cols}"


def trial_key(experiment: str, rows: int, cols: int, index: int, variant: str = "") -> str:
    """Stable name of a trial, also its file name: ``straight-3x3-004``, or with a variant
    ``stiffness-4x4-k0.6-004``."""
    middle = f"-{variant}" if variant else ""
    return f"{experiment}-{rows}x{cols}{middle}-{index:03d}"


def trial_seed(
    base_seed: int, experiment: str, rows: int, cols: int, index: int, variant: str = ""
) -> int:
    """63-bit seed from a SHA-256 of the base seed and the trial key (order independent)."""
    text = f"{base_seed}/{trial_key(experiment, rows, cols, index, variant)}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") >> 1


def pair_seed(base_seed: int, spec: TrialSpec) -> int:
    """The seed of the trial's key without its variant: shared by every variant of one
    trial index (what ``faults`` draws its failed modules from)."""
    return trial_seed(base_seed, spec.experiment, spec.rows, spec.cols, spec.index)


def plan(
    settings: Settings,
    sizes: Sequence[tuple[int, int]] | None = None,
    trials: int | None = None,
    variants: Sequence[str] | None = None,
) -> list[TrialSpec]:
    """Every trial of the reproduction, largest robots first (they take longest)."""
    proto = settings.protocol
    sizes = proto.sizes if sizes is None else tuple(sizes)
    trials = proto.trials if trials is None else trials
    variants = proto.variants if variants is None else tuple(variants)
    checks.raise_if(proto.check_variants(variants), "plan")
    if proto.variants and not variants:
        checks.raise_if(["variants: none given"], "plan")
    specs = [
        TrialSpec(
            settings.experiment,
            r,
            c,
            k,
            trial_seed(settings.base_seed, settings.experiment, r, c, k, v),
            v,
        )
        for r, c in sizes
        for v in (proto.sort_variants(variants) if variants else [""])
        for k in range(trials)
    ]
    return sorted(specs, key=lambda s: (-s.rows * s.cols, s.key))


def scenario_for(
    spec: TrialSpec,
    settings: Settings,
    params_file: str | None = None,
    program_file: str | None = None,
) -> Scenario:
    """The validated scenario of one trial (``params_file``, ``program_file``: where the
    parameters and the C program lie here)."""
    proto = settings.protocol
    base = proto.scenario(spec.rows, spec.cols)
    for key, values in settings.sets:
        if len(values) == 1:
            base = set_value(base, key, values[0])
    changes = {
        "fidelity": settings.fidelity,
        "controller": settings.controller,
        "params_file": params_file or settings.params_file,
        "duration_s": settings.duration_s,
    }
    program = program_file or (settings.program.path if settings.program else None)
    if program is not None:
        changes["controller"] = "program"
        changes["controller_params"] = {"program": program}
    changes = {k: v for k, v in changes.items() if v is not None}
    scenario = base.replace(seed=spec.seed, **changes)
    if settings.program_cflags:  # after the scenario file's own cflags (the last -D wins)
        if scenario.controller != "program":
            raise checks.ParameterError(
                [DEFINE_NEEDS_PROGRAM.format(scenario.controller)], f"trial {spec.key}"
            )
        params = dict(scenario.controller_params)
        params["cflags"] = [*params.get("cflags", ()), *settings.program_cflags]
        scenario = scenario.replace(controller_params=params)
    if spec.variant:
        checks.raise_if(proto.check_variants([spec.variant]), f"trial {spec.key}")
        scenario = proto.vary(scenario, spec.variant, pair_seed(settings.base_seed, spec))
    return scenario.validate()


_RANGE = re.compile(r"^(\d+)-(\d+)$")


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """'1-7', '3', '2,4,6' or '2x3' (comma separated) -> [(rows, cols), ...] in order."""
    from kilotwin.models.kilobot import KilobotParams
    from kilotwin.models.lattice import layout_problems
    from kilotwin.models.layout import max_side
    from kilotwin.twin.scenario import ArenaConfig

    # no side beyond what fits the protocols' arena is expanded (1-100000 is refused at once)
    kb, arena_m = KilobotParams(), ArenaConfig().size_m
    largest = max_side(arena_m, kb.rest_spacing_m, kb.holder_radius_m)
    out: list[tuple[int, int]] = []
    problems: list[str] = []
    for token in (t.strip().lower() for t in text.split(",")):
        match = _RANGE.match(token)
        try:
            if match:
                lo, hi = int(match[1]), int(match[2])
                if lo > hi:
                    problems.append(f"sizes: empty range {token!r}")
                dims = [(n, n) for n in range(lo, min(hi, largest + 1) + 1)]
            elif "x" in token:
                r, c = (int(p) for p in token.split("x"))
                dims = [(r, c)]
            else:
                dims = [(int(token), int(token))]
        except ValueError:
            problems.append(f"sizes: expected N, N-M or RxC, got {token!r}")
            continue
        if any(min(r, c) > largest for r, c in dims):
            problems.append(
                f"sizes: {token}: a lattice with both sides above {largest} modules cannot "
                f"fit the {arena_m:g} m arena"
            )
            continue
        for r, c in dims:
            problems += [f"sizes: {r}x{c}: {p}" for p in layout_problems(r, c)]
            if (r, c) not in out:
                out.append((r, c))
    if not out and not problems:
        problems.append("sizes: none given")
    checks.raise_if(problems, "sizes")
    return out


# --- a user's scenario file, and a --set sweep -------------------------------------------

FILE_TRIALS = 5  # trials per size of a user's scenario file unless --trials says


def experiment_name(path: str) -> str:
    """The experiment (and trial key) name of a scenario file: its stem, in [A-Za-z0-9_-]."""
    import pathlib

    return re.sub(r"[^A-Za-z0-9_-]+", "_", pathlib.Path(path).stem) or "scenario"


def _file_protocol(settings: Settings) -> Protocol:
    """A scenario file as a protocol: its own size, FILE_TRIALS trials, no variants."""
    import pathlib

    from kilotwin.twin.scenario import parse_scenario

    name = settings.scenario_file or "scenario.toml"
    path = pathlib.Path(name)
    # its relative paths are read beside the file where it is (as `run FILE` does)
    folder = path.resolve().parent if path.is_file() else None
    scenario = parse_scenario(settings.scenario_text, path.suffix, path.name, folder=folder)

    def make(rows: int, cols: int) -> Scenario:
        return scenario.replace(lattice=dataclasses.replace(scenario.lattice, rows=rows, cols=cols))

    return Protocol(
        settings.experiment,
        ((scenario.lattice.rows, scenario.lattice.cols),),
        FILE_TRIALS,
        f"the scenario file {name}",
        make,
    )


def parse_set(text: str) -> tuple[str, tuple[str, ...]]:
    """``lattice.stiffness_n_per_m=0.2,0.6,2`` -> ("lattice.stiffness_n_per_m", ("0.2", ...))."""
    key, sep, values = text.partition("=")
    parts = tuple(v.strip() for v in values.split(","))
    if not sep or not key.strip() or not all(parts):
        raise ValueError(f"expected KEY=VALUE or KEY=V1,V2,..., got {text!r}")
    return key.strip(), parts


def _value(text: str):
    """A --set value as TOML/JSON would read it: numbers, true/false, else the string."""
    import json

    try:
        return json.loads(text)
    except ValueError:
        return text


def set_value(scenario: Scenario, key: str, text: str) -> Scenario:
    from kilotwin.twin.scenario import set_key

    return set_key(scenario, key, _value(text))


def sweep_order(variant: str) -> tuple:
    value = variant.partition("=")[2]
    number = _value(value)
    return (0, float(number), "") if isinstance(number, (int, float)) else (1, 0.0, value)


def _with_sweep(proto: Protocol, key: str, values: tuple[str, ...]) -> Protocol:
    """``proto`` with one variant ``KEY=VALUE`` per value of the sweep."""

    def problem(variant: str) -> str | None:
        name, _, value = variant.partition("=")
        if name != key or value not in values:
            return f"expected {key}=VALUE with VALUE in {', '.join(values)}, got {variant!r}"
        return None

    def vary(base: Scenario, variant: str, pair_seed: int) -> Scenario:
        return set_value(base, key, variant.partition("=")[2])

    return dataclasses.replace(
        proto,
        variants=tuple(f"{key}={v}" for v in values),
        vary=vary,
        variant_problem=problem,
        variant_order=sweep_order,
    )
