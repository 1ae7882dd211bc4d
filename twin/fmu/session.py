"""``TwinSession``: one Trial driven in co-simulation steps (plain Python, no FMU needed).

The FMU slave delegates everything to it. A session applies the host's inputs
(trajectory bit, shape command, motor overrides), advances the twin by whole
internal steps (``scenario.cosim_step_s``) with exactly the loop of
``twin.run.run`` (so the same seed gives the same trajectory to the bit),
computes the outputs, and saves and restores its whole state as bytes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pickle
from collections.abc import Mapping
from typing import Any

import numpy as np

from kilotwin.controllers.base import controller_info
from kilotwin.models import portable_math as pm
from kilotwin.twin.fmu.variables import CHANNEL_FIELDS, NO_OVERRIDE, NOISE_FIELDS, TARGET_CODES
from kilotwin.twin.measures import distortion_deg
from kilotwin.twin.overhead import robot_heading_rad
from kilotwin.twin.scenario import PathConfig, Scenario
from kilotwin.twin.trial import StopReason, Trial

STATE_FORMAT = 2  # 2: the revolution sweep moved into Trial state
SPEED_SAMPLE_S = 1.0  # spec 3.1: CoM displacements sampled every second
_STEP_TOLERANCE = 1e-6  # relative slack when checking that a step is whole internal steps
# Saved states start with this header: magic, format version and a SHA-256 of the rest,
# checked before anything is unpickled (other or damaged bytes are refused, never loaded).
# It guards against mistakes (a foreign or truncated blob), not against a crafted one.
STATE_MAGIC = b"KILOTWIN-FMU-STATE\0"
STATE_HEADER_BYTES = len(STATE_MAGIC) + 2 + 32  # magic, version (2 bytes), SHA-256


def pack_state(payload: Any) -> bytes:
    """``payload`` pickled behind the header (magic, version, digest)."""
    body = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
    version = STATE_FORMAT.to_bytes(2, "big")
    return STATE_MAGIC + version + hashlib.sha256(body).digest() + body


def unpack_state(blob: bytes, what: str = "state") -> Any:
    """The payload of :func:`pack_state`; ValueError for bytes it did not write."""
    return pickle.loads(check_state_header(blob, what))


def check_state_header(blob: bytes, what: str = "state") -> bytes:
    """The pickled body of a :func:`pack_state` blob, its header checked (nothing is
    unpickled); ValueError naming what is wrong for bytes it did not write."""
    blob = bytes(blob)
    head = len(STATE_MAGIC)
    if not blob.startswith(STATE_MAGIC) or len(blob) < STATE_HEADER_BYTES:
        raise ValueError(f"set_state: the {what} is not a kilotwin FMU state")
    version = int.from_bytes(blob[head : head + 2], "big")
    if version != STATE_FORMAT:
        raise ValueError(
            f"set_state: the {what} has format {version}; this kilotwin reads {STATE_FORMAT}"
        )
    digest, body = blob[head + 2 : STATE_HEADER_BYTES], blob[STATE_HEADER_BYTES:]
    if hashlib.sha256(body).digest() != digest:
        raise ValueError(f"set_state: the {what} is damaged (its digest does not match)")
    return body


def apply_parameters(base: Scenario, values: Mapping[str, Any]) -> Scenario:
    """``base`` with the FMU parameter values applied (names as in fmu.variables)."""
    lattice = dataclasses.replace(
        base.lattice,
        stiffness_n_per_m=float(values["stiffness_n_per_m"]),
        damping_n_s_per_m=float(values["damping_n_s_per_m"]),
    )
    noise = dataclasses.replace(base.noise, **{k: float(values[k]) for k in NOISE_FIELDS})
    channel = dataclasses.replace(
        base.channel, **{field: float(values[name]) for name, field in CHANNEL_FIELDS.items()}
    )
    thresholds = dict(base.controller_params)
    for name in thresholds:
        if name in values:
            thresholds[name] = values[name]
    return base.replace(
        seed=int(values["seed"]),
        lattice=lattice,
        noise=noise,
        channel=channel,
        controller_params=thresholds,
    ).validate()


class TwinSession:
    """A Trial advanced by a host in communication steps, with inputs, outputs and state."""

    def __init__(self, scenario: Scenario, host_drives_target: bool = True):
        if host_drives_target:
            overhead = dataclasses.replace(scenario.overhead, path=PathConfig(kind="none"))
            scenario = scenario.replace(overhead=overhead)
        self.scenario = scenario.validate()
        self.host_drives_target = host_drives_target
        self.trial = Trial(self.scenario)
        lat = self.scenario.lattice
        self.rows, self.cols = lat.rows, lat.cols
        self.n_modules = lat.rows * lat.cols
        self.internal_step_s = self.scenario.cosim_step_s
        info = controller_info(self.scenario.controller)
        self._target_modules = list(range(self.n_modules)) if info.ark_bit_to_all else [0]
        self._fingerprint = json.dumps(self.scenario.to_mapping(), sort_keys=True)
        self._names = [
            (f"module[{k}].x_m", f"module[{k}].y_m", f"module[{k}].heading_rad")
            for k in range(1, self.n_modules + 1)
        ]
        # inputs as the host set them, and as last delivered to the firmware
        self.target = 0
        self.deform = False
        self.duty_override = np.full((self.n_modules, 2), NO_OVERRIDE, dtype=np.int64)
        self._next_target_s = 0.0  # the bit goes out on ARK's feedback period, as a bit
        self._sent_deform = False  # ... and undeformed
        # measures built from samples as they come
        self._success = False
        self._wall = False
        self._speed_path_m = 0.0
        self._speed_last_com: np.ndarray | None = None
        self._speed_next_s = 0.0
        self.outputs: dict[str, float | bool] = {}
        self.trial.advance(0.0)  # the tracker sample at t = 0, as run() takes it
        self._speed_sample()
        self._update_outputs()

    # --- time ---------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time of the twin."""
        return self.trial.world.time_s

    def steps_for(self, step_s: float) -> int:
        """How many internal steps make ``step_s``; ValueError unless a whole positive number."""
        ratio = step_s / self.internal_step_s
        n = round(ratio) if math.isfinite(ratio) else 0
        if n < 1 or abs(ratio - n) > _STEP_TOLERANCE * n:
            raise ValueError(
                f"communication step {step_s!r} s is not a whole multiple of the internal "
                f"step {self.internal_step_s} s"
            )
        return n

    @property
    def max_step_s(self) -> float:
        """The longest communication step taken: the scenario's duration (so one call's work
        is bounded by one whole trial's; a host wanting more takes several steps)."""
        return max(self.scenario.duration_s, self.internal_step_s)

    def step_problem(self, step_s: float) -> str | None:
        """Why a step of ``step_s`` with the inputs as set would be refused, or None. Checked
        before anything changes, so that a refused step leaves the session as it was."""
        if not (isinstance(step_s, (int, float)) and math.isfinite(step_s)) or step_s <= 0:
            return f"communication step {step_s!r} s: must be a finite number > 0"
        if step_s > self.max_step_s * (1 + _STEP_TOLERANCE):
            return (
                f"communication step {step_s!r} s is longer than the {self.max_step_s:g} s "
                "this FMU takes in one call (the scenario's duration); take several steps"
            )
        try:
            self.steps_for(step_s)
            self._input_problems()
        except ValueError as err:
            return str(err)
        return None

    def advance(self, step_s: float) -> None:
        """Apply the inputs, then run ``step_s`` of simulated time (whole internal steps)."""
        problem = self.step_problem(step_s)
        if problem is not None:
            raise ValueError(problem)
        n = self.steps_for(step_s)
        self._apply_inputs()
        override = None if np.all(self.duty_override < 0) else self.duty_override.copy()
        until_s = self.time_s + n * self.internal_step_s
        while True:  # a stop rule that holds is an output; the host decides when to stop
            # to the next speed sample at most: the compiled steps report progress once
            # per run of steps, and the CoM must be read at the step the sample falls on
            piece_s = min(until_s, max(self._speed_next_s, self.time_s + self.internal_step_s))
            reason = self.trial.advance(piece_s, override, on_step=self._speed_sample)
            self._success |= reason is StopReason.SUCCESS
            self._wall |= reason is StopReason.WALL
            if self.trial.steps_until(until_s) == 0:
                break
        self._update_outputs()

    # --- inputs -------------------------------------------------------------------------
    def _apply_inputs(self) -> None:
        self._input_problems()
        runtime = self.trial.runtime
        # ARK sends the bit every feedback period, a repeated value too (a rule module
        # corrects once per bit received): the input is its level, sent on that period.
        if self.host_drives_target and self.time_s >= self._next_target_s - 1e-9:
            message = {"target": TARGET_CODES[self.target]}
            for m in self._target_modules:
                runtime.send_ark(m, message)
            self._next_target_s += self.scenario.overhead.feedback_period_s
        if bool(self.deform) != self._sent_deform:
            self._sent_deform = bool(self.deform)
            runtime.broadcast_ark({"deform": self._sent_deform})

    def _input_problems(self) -> None:
        """ValueError naming the first input out of its range."""
        if self.target not in range(len(TARGET_CODES)):
            raise ValueError(
                f"target: expected 0 (forward), 1 (left) or 2 (right), got {self.target!r}"
            )
        bad = (self.duty_override < NO_OVERRIDE) | (self.duty_override > 255)
        if bad.any():
            m, s = np.argwhere(bad)[0]
            raise ValueError(
                f"module[{m + 1}].{('left', 'right')[s]}_duty_override: expected "
                f"{NO_OVERRIDE} or 0..255, got {int(self.duty_override[m, s])}"
            )

    # --- samples and measures -----------------------------------------------------------
    def _speed_sample(self, *_step: int) -> None:
        """CoM sampled every second of physics time, for the speed output (spec 3.1)."""
        t = self.time_s
        if t < self._speed_next_s - 1e-9:
            return
        self._speed_next_s += SPEED_SAMPLE_S
        com = self.trial.world.module_xy_m().mean(axis=0)
        if self._speed_last_com is not None:
            self._speed_path_m += pm.hypot(*(float(v) for v in com - self._speed_last_com))
        self._speed_last_com = com

    def _update_outputs(self) -> None:
        world = self.trial.world
        xy = world.module_xy_m()
        headings = world.module_heading_rad()
        com = xy.mean(axis=0)
        t = self.time_s
        out: dict[str, float | bool] = {
            "com_x_m": float(com[0]),
            "com_y_m": float(com[1]),
            "heading_rad": robot_heading_rad(headings),
            "speed_m_s": self._speed_path_m / t if t > 0 else 0.0,
            "distortion_deg": (
                float(distortion_deg(xy, self.rows, self.cols))
                if self.n_modules > 1 and self.scenario.lattice.links != "none"
                else math.nan
            ),
            "success": self._success,
            "wall_touched": self._wall,
        }
        for (nx, ny, nh), (x, y), h in zip(
            self._names, xy.tolist(), headings.tolist(), strict=True
        ):
            out[nx], out[ny], out[nh] = x, y, h
        self.outputs = out

    # --- state --------------------------------------------------------------------------
    _FIELDS = (
        "target",
        "deform",
        "duty_override",
        "_next_target_s",
        "_sent_deform",
        "_success",
        "_wall",
        "_speed_path_m",
        "_speed_last_com",
        "_speed_next_s",
    )

    def get_state(self) -> bytes:
        """Everything needed to continue bit-identically, as bytes (pickle)."""
        state = {
            "format": STATE_FORMAT,
            "scenario": self._fingerprint,
            "trial": self.trial.get_state(),
            "session": {k: getattr(self, k) for k in self._FIELDS},
        }
        return pack_state(state)

    def set_state(self, blob: bytes) -> None:
        """Restore a state from ``get_state`` of a session of the same scenario (the header
        is checked before anything is unpickled)."""
        state = unpack_state(blob, "session state")
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError("set_state: not a kilotwin FMU state (or another format version)")
        if state["scenario"] != self._fingerprint:
            raise ValueError("set_state: the state belongs to another scenario or parameters")
        self.trial.set_state(state["trial"])  # exact, kinematics included (World.set_state)
        for k, value in state["session"].items():
            setattr(self, k, value.copy() if isinstance(value, np.ndarray) else value)
        self._update_outputs()
