"""``Trial``: the parts of one running trial, built from a scenario, and its one stepping call.

``Trial.advance(until_s)`` is the loop every user shares (``run()``, the FMU session,
the benches): at each co-simulation step the tracker samples (when due), ARK answers
and the stop rules are checked, then every firmware tick due runs, the modules'
duties go to the physics, and MuJoCo steps. The builders below make the parts; the
trial only orders them.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from kilotwin.controllers.base import (
    COMPILED_BY_DEFAULT,
    Controller,
    ControllerInfo,
    build_name,
    build_note,
    effective_params,
    get_controller,
    missing_methods,
)
from kilotwin.controllers.faults import FailedModule
from kilotwin.models import checks
from kilotwin.models.calibration import ModuleSetup
from kilotwin.models.drive import DriveParams
from kilotwin.models.fidelity import Fidelity, get_fidelity
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.lattice import LatticeLayout, build_lattice
from kilotwin.models.pace import get_pace
from kilotwin.twin.arena import add_arena, touching_wall
from kilotwin.twin.channel import IRChannel
from kilotwin.twin.compiled_window import CompiledWindow, Stop
from kilotwin.twin.compiled_window import compiled_window_available as window_available
from kilotwin.twin.firmware import FirmwareRuntime, runtime_streams
from kilotwin.twin.measures import SuccessRule
from kilotwin.twin.module_firmware import MotorCalibration
from kilotwin.twin.overhead import Ark
from kilotwin.twin.recorder import Recorder
from kilotwin.twin.scenario import Scenario, ambient_light
from kilotwin.twin.world import World

# Streams spawned from the scenario seed, by purpose (never reorder: it changes results).
_STREAM_FIRMWARE, _STREAM_MOTORS, _STREAM_START, _STREAM_IDS = 0, 1, 2, 3
_WHOLE_STEPS = 1e-6  # a span within this many steps of a whole number is that number
_SAMPLE_TOLERANCE_S = 1e-9  # the tracker samples when its period is due to a nanosecond
_PYTHON_STEP = (Stop.ROOM, Stop.KERNEL)  # the compiled steps leave this step to Python
# INFO: which build a controller name runs where that is not its fast one (base.build_note)
_LOG = logging.getLogger(__name__)


class StopReason(enum.Enum):
    """Why a trial ended (the value is the ``status`` written in summary.json)."""

    SUCCESS = "success"
    TIMEOUT = "timeout"
    WALL = "wall"
    DIVERGED = "diverged"
    PROGRAM_CRASHED = "program-crashed"  # a module's C program faulted or never yielded


def module_params(scenario: Scenario) -> KilobotParams:
    """The module's parameters with the scenario's springs (spring limit and spacing too),
    on the floor of the scenario's pace profile (models/pace.py)."""
    return get_pace(scenario.pace).kilobot(KilobotParams(spring=scenario.lattice.spring))


def build_world(
    scenario: Scenario, level: Fidelity, kilobot: KilobotParams, drive: DriveParams, rng
) -> tuple[World, LatticeLayout]:
    """The compiled lattice in its arena, and the layout that names its modules."""
    lat, layout = scenario.lattice, scenario.layout()
    spec = build_lattice(
        lat.rows,
        lat.cols,
        level,
        params=kilobot,
        links=lat.links,
        spacing_m=layout.spacing_m,
        heading_rad=layout.heading_rad,
        centre_xy_m=layout.centre_xy_m,
        positions_xy_m=layout.positions_xy_m,
        headings_rad=layout.headings_rad,
    )
    add_arena(spec, scenario.arena.size_m)
    world = World(spec, layout, level, kilobot, drive, scenario.noise, rng)
    return world, layout


def controller_kwargs(scenario: Scenario) -> dict:
    """The constructor keywords of the scenario's controller: the scenario's
    ``controller_params`` (protocol defaults, e.g. deform's alpha = 50) with the parameter
    file's values on top: a file always wins over the protocol."""
    registered = get_controller(scenario.controller)
    info = registered.info
    kwargs = dict(scenario.controller_params)
    if scenario.params_file is not None:
        if info.params_class is None:  # a flat file of the constructor's keywords
            kwargs.update(
                registered.keywords().values_from_file(scenario.params_file, scenario.controller)
            )
        else:
            kwargs.update(info.params_class.values_from_file(scenario.params_file))
    return kwargs


def effective_controller_params(controller: object, scenario: Scenario) -> dict:
    """What the controller runs with: its own ``effective_params()`` where it has one (every
    field of a rule controller's parameter set), else the keywords it was built from."""
    reported = effective_params(controller)  # a failed module answers for its inner one
    if reported is not None:
        return reported
    kwargs = controller_kwargs(scenario)
    return {k: v for k, v in kwargs.items() if isinstance(v, (int, float, str, bool))}


def make_controllers(scenario: Scenario, n: int) -> list:
    """One controller instance per module, from the registry, overrides and file.

    ``rule`` and ``rule-leaderless`` make their C build where a C compiler is found, else
    their Python build, and then say so in one INFO record (not shown unless logging is
    configured: the same trial to the bit either way).
    """
    registered = get_controller(scenario.controller)
    note = build_note(scenario.controller)
    if note is not None:
        _LOG.info(note)
    factory, info = registered.factory, registered.info
    kwargs = controller_kwargs(scenario)
    if info.shared_params is not None:  # the scenario's own (an MPC's pace): the user's win
        kwargs = {**info.shared_params(scenario), **kwargs}
    try:
        first = factory(**kwargs)
    except TypeError as err:  # arguments the controller does not take
        raise checks.ParameterError([f"controller_params: {err}"], "controller") from err
    except checks.ParameterError as err:
        from kilotwin.controllers import c_build

        name = scenario.controller
        if name in COMPILED_BY_DEFAULT and isinstance(err.__cause__, c_build.ProgramBuildError):
            found = f"{build_name(name)!r} where a C compiler is found ({c_build.find_compiler()})"
            raise checks.ParameterError(
                [f"controller {name!r} runs {found}, and it did not build:", *err.problems],
                "controller",
            ) from err
        raise
    except ModuleNotFoundError:
        raise  # a missing package: the command line names the extra that installs it
    except Exception as err:  # the user's class raised: named, before anything is written
        raise checks.ParameterError(
            [f"controller: making {scenario.controller!r} raised {type(err).__name__}: {err}"],
            "controller",
        ) from err
    missing = missing_methods(first)
    if missing:  # a factory function's product, checked once it exists
        raise checks.ParameterError(
            [
                f"controller: {scenario.controller!r} made a {type(first).__name__}, which has no "
                f"{', '.join(missing)}"
            ],
            "controller",
        )
    controllers = [first] + [factory(**kwargs) for _ in range(n - 1)]
    controllers = with_programs(controllers, scenario)
    for fault in scenario.faults:
        k = fault.module - 1
        controllers[k] = FailedModule(controllers[k], fault.motors_off, fault.ir_off, fault.after_s)
    return controllers


def table_program(scenario: Scenario, k: int) -> Controller:
    """One module's instance of the ``[[programs]]`` table k's program (its build is
    cached by content); a build error names the table."""
    from kilotwin.controllers.c_build import ProgramBuildError
    from kilotwin.controllers.c_program import KilobotProgram

    prog = scenario.programs[k]
    try:
        return KilobotProgram(program=prog.file, cflags=prog.cflags)
    except ProgramBuildError as err:
        raise checks.ParameterError([f"programs[{k}].file: {err}"], "programs") from err


def with_programs(controllers: list, scenario: Scenario) -> list:
    """``controllers`` with the modules of each ``[[programs]]`` table running its own
    instance of the table's program."""
    out = list(controllers)
    for k, prog in enumerate(scenario.programs):
        for module in prog.modules:
            out[module - 1] = table_program(scenario, k)
    return out


def controller_build_problems(scenario: Scenario) -> list[str]:
    """Why one module's controller cannot be made for ``scenario`` (its class raises, or
    makes no controller), found by making one: what a batch checks before it starts
    workers, so the trials do not each raise."""
    try:  # faults wrap it, and the tables' programs replace it: not needed here
        make_controllers(scenario.replace(faults=(), programs=()), 1)
        for k in range(len(scenario.programs)):
            table_program(scenario, k)
    except checks.ParameterError as err:
        return list(err.problems)
    return []


def build_runtime(
    scenario: Scenario,
    controllers: list,
    setup: ModuleSetup,
    seed: int,
    skip_idle_ticks: bool,
    compiled: bool | None = None,
) -> FirmwareRuntime:
    """Every module's firmware with its controller, calibrated duties and the IR channel."""
    lat, n = scenario.lattice, len(controllers)
    duty, turn = int(round(setup.calibrated_duty())), int(round(setup.turn_duty()))
    calibration = MotorCalibration(duty, duty, turn, turn)
    channel_rng = np.random.default_rng(runtime_streams(seed, n).channel)
    return FirmwareRuntime(
        controllers,
        [calibration] * n,
        rows=lat.rows,
        cols=lat.cols,
        seed=seed,
        channel=IRChannel(n, scenario.channel, channel_rng),
        skip_idle_ticks=skip_idle_ticks,
        compiled=compiled,
    )


def module_uids(info: ControllerInfo, n: int, rng: np.random.Generator) -> list[int]:
    """Row-major uids 1..n, or a seeded random order for controllers that declare it."""
    if not info.random_ids:
        return list(range(1, n + 1))
    return [int(u) for u in rng.permutation(n) + 1]


class Trial:
    """The parts of one running trial, built from a scenario (``setup`` is the constructor).

    ``skip_idle_ticks=False`` runs every firmware tick of every module: the
    reference that the default (skip ticks with nothing due) equals, bit for bit.
    ``compiled_runtime=False`` keeps the firmware runtime in Python where the
    default hands it to twin/c/runtime.c (compiled controllers only; equal to the bit).
    ``compiled_window=False`` keeps each co-simulation step in Python where the default
    runs the steps between tracker samples in twin/c/window.c (with the compiled runtime
    only; equal to the bit).
    """

    def __init__(
        self,
        scenario: Scenario,
        out_dir: Path | None = None,
        *,
        skip_idle_ticks: bool = True,
        compiled_runtime: bool | None = None,
        compiled_window: bool | None = None,
    ):
        scenario.validate()
        self.scenario = scenario
        self.level = get_fidelity(scenario.fidelity)
        self.controller_info = get_controller(scenario.controller).info
        streams = np.random.SeedSequence(scenario.seed).spawn(4)
        self.kilobot = module_params(scenario)
        setup = ModuleSetup(scenario.fidelity, kilobot=self.kilobot, pace=scenario.pace)
        if self.level.rotors:
            drive = DriveParams()  # unused: the rotors drive the vibration level
        else:  # the scenario's own calibration, else the level's fit at its pace
            drive = scenario.drive if scenario.drive is not None else setup.drive_params()
        self.drive = drive
        motors_rng = np.random.default_rng(streams[_STREAM_MOTORS])
        self.world, self.layout = build_world(scenario, self.level, self.kilobot, drive, motors_rng)
        self._jitter_headings(np.random.default_rng(streams[_STREAM_START]))
        n = self.layout.n_modules
        firmware_seed = int(streams[_STREAM_FIRMWARE].generate_state(1)[0])
        controllers = make_controllers(scenario, n)
        self.controller_params = effective_controller_params(controllers[0], scenario)
        self.runtime = build_runtime(
            scenario, controllers, setup, firmware_seed, skip_idle_ticks, compiled_runtime
        )
        ids_rng = np.random.default_rng(streams[_STREAM_IDS])
        self.uids = module_uids(self.controller_info, n, ids_rng)
        if not scenario.lattice.default_ids:  # [lattice] first_id / ids: kilo_uid as given
            self.uids = scenario.lattice.module_uids()
        if self.controller_info.random_ids or not scenario.lattice.default_ids:
            for m, uid in enumerate(self.uids):
                self.runtime.firmware(m).uid = uid
        overhead = scenario.overhead
        if self.controller_info.needs_tracked_state:  # oracle: ARK broadcasts all poses
            overhead = dataclasses.replace(overhead, broadcast_state=True)
        self.ark = Ark(overhead, n)
        self.recorder = Recorder(n, out_dir)
        self.steps_per_cosim = round(scenario.cosim_step_s / self.world.timestep_s)
        self._cosim_step_s = self.steps_per_cosim * self.world.timestep_s
        self._full_duties = False  # hand the physics all duties next step (not only changes)
        self.events: list[dict] = []
        self.stop_message = ""  # what the last stop reason returned said, in words
        self._next_sample_s = 0.0
        self.success_rule = SuccessRule(scenario.success)  # the one coding, online
        # the steps between samples in C (twin/compiled_window.py): built once the runtime
        # runs compiled; False: never; None: where it builds
        self._window_wanted = compiled_window is not False and not scenario.lights
        if compiled_window:  # required: say why it cannot run, before anything runs
            why = self.runtime.compiled_unsupported()
            if compiled_runtime is False:
                why = "compiled_runtime=False"
            if why is None and scenario.lights:
                why = "[[lights]]: each step reads the light at each module"
            if why is None and not window_available():
                why = "twin/c/window.c does not build here"
            if why is not None:
                raise RuntimeError(f"Trial(compiled_window=True): {why}")
        self._window: CompiledWindow | None = None

    @property
    def cosim_step_s(self) -> float:
        """One co-simulation step: a whole number of physics steps."""
        return self._cosim_step_s

    def _jitter_headings(self, rng: np.random.Generator) -> None:
        """Turn each module by a small random angle about its centre (springs follow)."""
        jitter = np.radians(self.scenario.start.heading_jitter_deg)
        if jitter > 0:
            self.world.turn_modules(rng.uniform(-jitter, jitter, self.layout.n_modules))

    def log(self, t_s: float, kind: str, **details) -> None:
        self.events.append({"t_s": t_s, "kind": kind, **details})
        self.recorder.event(t_s, kind, **details)

    def steps_until(self, until_s: float) -> int:
        """Co-simulation steps from now to ``until_s`` (a partial last step counts as one)."""
        ratio = (until_s - self.world.time_s) / self._cosim_step_s
        whole = round(ratio)
        return max(0, whole if abs(ratio - whole) < _WHOLE_STEPS else math.ceil(ratio))

    def advance(
        self,
        until_s: float,
        duty_override: np.ndarray | None = None,
        on_step: Callable[[int, int], None] | None = None,
    ) -> StopReason | None:
        """Step to ``until_s``, or to the first stop; the stop's reason, or None at ``until_s``.

        Tracker, ARK and stop rules run at every step's start and at ``until_s``; the
        physics' health is checked before returning. ``duty_override`` (n, 2) replaces
        the firmware's duties where >= 0 (FMU input); ``on_step(k, n)`` is called after each
        step (progress bars; the compiled steps call it once per run of steps, at
        the last). A trial stopped early continues on the next call.
        """
        n = self.steps_until(until_s)
        step, data = self._step_at, self.world.data
        k = 0
        while k < n:
            t = float(data.time)  # world.time_s
            if self.sample_due(t):
                reason = self.sample_and_command(t)
                if reason is not None:
                    return reason
            window = self._window_now() if duty_override is None else None
            if window is not None:  # the steps up to the next sample, in C
                done, stop = window.run(n - k, self._next_sample_s - _SAMPLE_TOLERANCE_S)
                if stop is Stop.HEALTH:  # the last step counts once its health is checked
                    if done > 1 and on_step is not None:
                        on_step(k + done - 1, n)
                    self.world.check_health()  # raises (its flag is the same test)
                k += done
                if done and on_step is not None:  # once per run of steps, not per step
                    on_step(k, n)
                window.raise_stop(stop)  # an error, after the steps done are reported
                if stop not in _PYTHON_STEP or k >= n:
                    continue
                t = float(data.time)  # Python takes this step (it grows the on-air list)
            step(t, duty_override)
            k += 1
            if on_step is not None:
                on_step(k, n)
        reason = self.sample_and_command(self.world.time_s)
        self.world.check_health()  # whoever called reads positions next
        return reason

    def _window_now(self) -> CompiledWindow | None:
        """The compiled steps, where they can take the next step (else None: Python's)."""
        if not self._window_wanted or self._full_duties or not self.runtime.compiled:
            return None
        if self.world.motors._last_rows is None:  # nothing applied yet: a full apply first
            return None
        if self._window is None:
            if not window_available():
                self._window_wanted = False
                return None
            self._window = CompiledWindow(self.world, self.runtime, self._cosim_step_s)
        return self._window

    def sample_and_command(self, t: float) -> StopReason | None:
        """Tracker sample, ARK messages and stop rules at time t (when the tracker is due).

        Returns SUCCESS or WALL when a stop rule holds (``stop_message`` says it in words),
        else None. Calling it again at the same time does nothing.
        """
        if not self.sample_due(t):
            return None
        self._next_sample_s += self.scenario.overhead.tracker_period_s
        xy = self.world.module_xy_m()
        heading = self.world.module_heading_rad()
        self.recorder.sample(t, xy, heading, self.runtime.colors())
        for msg in self.ark.update(t, xy, heading):
            if msg.module_index is None:
                self.runtime.broadcast_ark(msg.message)
            else:
                self.runtime.send_ark(msg.module_index, msg.message)
            if (msg.module_index is None or "target" not in msg.message) and (
                "tracked" not in msg.message
            ):
                self.log(t, "ark", to=msg.module_index, message=msg.message)
        arena = self.scenario.arena
        wall = touching_wall(xy, arena.size_m, self.kilobot.holder_radius_m)
        if wall is not None and arena.wall_touch_fails:
            self.stop_message = f"module {wall + 1} touched the arena wall at t = {t:.2f} s"
            return StopReason.WALL
        if self.success_rule.reached(float(xy[:, 0].mean()), float(xy[:, 1].mean())):
            self.stop_message = "success"
            return StopReason.SUCCESS
        return None

    def get_state(self) -> dict:
        """Everything needed to continue bit-identically (physics, firmware, channel, ARK)."""
        return {
            "world": self.world.get_state(),
            "runtime": self.runtime.get_state(),
            "ark": self.ark.get_state(),
            "next_sample_s": self._next_sample_s,
            "revolution": self.success_rule.state,
        }

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state`` (the recorder is not rewound)."""
        self.world.set_state(state["world"])
        self.runtime.set_state(state["runtime"])
        self.ark.set_state(state["ark"])
        self._next_sample_s = state["next_sample_s"]
        self.success_rule.state = tuple(state["revolution"])
        self._full_duties = True

    def sample_due(self, t_s: float) -> bool:
        """Whether the tracker samples at ``t_s`` (its period, to a nanosecond)."""
        return t_s >= self._next_sample_s - _SAMPLE_TOLERANCE_S

    @property
    def next_sample_s(self) -> float:
        """When the tracker samples next (``sample_and_command`` does it at or after this)."""
        return self._next_sample_s

    def step(self, duty_override: np.ndarray | None = None) -> None:
        """One co-simulation step: firmware ticks due now, duties, physics.

        ``duty_override`` (n, 2): where >= 0, that duty replaces the firmware's (FMU input).
        """
        self._step_at(self.world.time_s, duty_override)

    def _step_at(self, t: float, duty_override: np.ndarray | None) -> None:
        """:meth:`step` from time ``t`` (the world's time, read by the caller)."""
        world, runtime = self.world, self.runtime
        if self.scenario.lights:  # what each module's light sensor reads now
            runtime.set_lights(ambient_light(self.scenario.lights, world.module_xy_m()))
        if duty_override is None and not self._full_duties:
            # the ticks due, then only the modules whose duty changed; the channel reads
            # positions only when its window ends
            updates = runtime.step(t, world.module_xy_m)
            if updates:
                world.set_module_duties(updates)
        else:  # an FMU override, or the first step after one or after a restore
            runtime.advance(t, world.module_xy_m() if t >= runtime.slot_end_s else None)
            duties = self.runtime.duties(t)
            if duty_override is not None:
                duties = np.where(duty_override >= 0, duty_override, duties)
            self.world.set_duties(duties)
            self.runtime.reset_duty_updates()
            self._full_duties = duty_override is not None
        t_next = t + self._cosim_step_s
        # Health is checked whenever positions are read next (channel window end, tracker
        # sample): a divergence is caught within one window (32.8 ms) and never recorded.
        reads = t_next >= runtime.slot_end_s or self.sample_due(t_next)
        world.step_to(t_next, check_health=reads)
