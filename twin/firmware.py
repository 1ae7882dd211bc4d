"""The kilolib-like runtime: one :class:`ModuleFirmware` per module, all driven by ticks.

Each module ticks every ``tick_period_s`` at its own random phase. At a tick it
receives what arrived since its previous tick (IR messages with their distance
estimate, ARK messages), runs the controller's ``loop``, and, when its transmit
clock is due, offers ``message_tx`` to the :class:`~kilotwin.twin.channel.IRChannel`.
The channel is resolved once per tick window (slot) of ``tick_period_s``;
what it delivers reaches receivers at their first tick after the window.
Parameters and sources: docs/twin.md.
"""

from __future__ import annotations

import bisect
import copy
import dataclasses
import heapq
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kilotwin.controllers.base import Controller
from kilotwin.models import checks
from kilotwin.models.actuation import SPINUP_DUTY, SPINUP_S
from kilotwin.models.kilobot import TICK_PERIOD_S
from kilotwin.twin.channel import ChannelParams, IRChannel
from kilotwin.twin.compiled_runtime import CompiledTicks, unsupported

MESSAGE_BYTES = 9  # kilolib message_t data bytes (spec 1.1)
_IR, _ARK, _TX_OK = 0, 1, 2  # inbox item kinds


@dataclass(frozen=True)
class MotorCalibration:
    """One module's calibrated PWM duties (kilolib's EEPROM values), 0..255."""

    straight_left: int
    straight_right: int
    turn_left: int
    turn_right: int

    def problems(self) -> list[str]:
        """Every invalid field, named (empty when valid)."""
        return [
            f"{f.name}: expected an int in 0..255, got {getattr(self, f.name)!r}"
            for f in dataclasses.fields(self)
            if not _is_duty(getattr(self, f.name))
        ]

    def validate(self) -> MotorCalibration:
        """Self, or one ParameterError naming every bad field."""
        checks.raise_if(self.problems(), "MotorCalibration")
        return self


@dataclass(frozen=True)
class FirmwareParams:
    """Timing of the kilolib runtime shared by every module."""

    tick_period_s: float = TICK_PERIOD_S  # kilolib: timer 0 fires every 32.8 ms (spec 1.4)
    tx_period_ticks: int = 16  # kilolib: kilo_tx_period 3906 counts / 255 per tick -> 16th tick
    spinup_s: float = SPINUP_S  # kilolib spinup_motors(): 255/255 for 15 ms
    clock_rate_std: float = 0.0  # per-module relative clock-rate spread; optional, off

    def problems(self) -> list[str]:
        """Every invalid field, named (empty when valid)."""
        probs = checks.positive({"tick_period_s": self.tick_period_s, "spinup_s": self.spinup_s})
        probs += checks.non_negative({"clock_rate_std": self.clock_rate_std})
        if not isinstance(self.tx_period_ticks, int) or self.tx_period_ticks < 1:
            probs.append(f"tx_period_ticks: expected an int >= 1, got {self.tx_period_ticks!r}")
        if not probs and self.clock_rate_std >= 0.1:
            probs.append(f"clock_rate_std: must be < 0.1, got {self.clock_rate_std!r}")
        return probs

    def validate(self) -> FirmwareParams:
        """Self, or one ParameterError naming every bad field."""
        checks.raise_if(self.problems(), "FirmwareParams")
        return self


def _is_duty(value: object) -> bool:
    if type(value) is int:  # the common case, first
        return 0 <= value <= 255
    return isinstance(value, np.integer) and 0 <= value <= 255


class ModuleFirmware:
    """The kilolib API of one module (implements controllers.base.Firmware).

    ``ticks_per_s`` is 1 / 32.8 ms = 30.49 Hz: the real timer-0 period of kilolib
    (8 MHz / 1024 / 256), not the 32 of its header nor its TICKS_PER_SEC of 31, so
    controllers that count ticks see real time as a Kilobot does.
    """

    def __init__(
        self,
        uid: int,
        rows: int,
        cols: int,
        calibration: MotorCalibration,
        rng: np.random.Generator,
        params: FirmwareParams | None = None,
    ):
        params = (params or FirmwareParams()).validate()
        calibration.validate()
        self.uid = uid
        self.rows = rows
        self.cols = cols
        self.ticks_per_s = 1.0 / params.tick_period_s
        self.kilo_straight_left = int(calibration.straight_left)
        self.kilo_straight_right = int(calibration.straight_right)
        self.kilo_turn_left = int(calibration.turn_left)
        self.kilo_turn_right = int(calibration.turn_right)
        self.rng = rng
        self.spinup_s = params.spinup_s
        self.now_s = 0.0  # simulated time of the tick being run (set by the runtime)
        self.color: tuple[int, int, int] = (0, 0, 0)
        self._ticks = 0
        self._left = 0
        self._right = 0
        self._spin_start_s = -math.inf
        self._spin_end_s = -math.inf
        self._motors_changed = False

    @property
    def kilo_ticks(self) -> int:
        """Ticks since start (kilolib ``kilo_ticks``); 0 during setup and the first loop."""
        return self._ticks

    def set_motors(self, left: int, right: int) -> None:
        """Set the PWM duties (ints 0..255) from now on."""
        for name, value in (("left", left), ("right", right)):
            if not _is_duty(value):
                raise ValueError(
                    f"set_motors: {name} duty must be an int in 0..255, got {value!r} "
                    f"(module uid {self.uid})"
                )
        self._left = int(left)
        self._right = int(right)
        self._motors_changed = True

    def spinup_motors(self) -> None:
        """255/255 for ``spinup_s`` from now, then the duties of the last set_motors call."""
        self._spin_start_s = self.now_s
        self._spin_end_s = self.now_s + self.spinup_s
        self._motors_changed = True

    def set_color(self, rgb: tuple[int, int, int]) -> None:
        """Set the LED; each channel 0..3 as kilolib's RGB(r, g, b) macro."""
        if len(rgb) != 3 or not all(
            isinstance(c, (int, np.integer)) and not isinstance(c, bool) and 0 <= c <= 3
            for c in rgb
        ):
            raise ValueError(
                f"set_color: expected (r, g, b) with ints in 0..3 (kilolib RGB), got {rgb!r} "
                f"(module uid {self.uid})"
            )
        self.color = (int(rgb[0]), int(rgb[1]), int(rgb[2]))

    def duties_at(self, t_s: float) -> tuple[int, int]:
        """(left, right) duty the motors get at time ``t_s`` (at or after the last tick run)."""
        if self._spin_start_s <= t_s < self._spin_end_s:
            return SPINUP_DUTY, SPINUP_DUTY
        return self._left, self._right


@dataclass(frozen=True)
class RuntimeStreams:
    """The random streams of a firmware runtime, spawned from its seed (order fixed)."""

    modules: list[np.random.SeedSequence]  # one per module's own generator
    clocks: np.random.SeedSequence  # tick phases, clock rates, first transmit slots
    channel: np.random.SeedSequence  # the IR channel's losses, noise and collisions


def runtime_streams(seed: int, n: int) -> RuntimeStreams:
    """Streams for ``n`` modules from ``seed``: the channel's is handed to whoever builds it."""
    children = np.random.SeedSequence(seed).spawn(n + 2)
    return RuntimeStreams(modules=children[:n], clocks=children[n], channel=children[n + 1])


class FirmwareRuntime:
    """All modules' firmware, the IR channel between them and the ARK inbox.

    ``seed`` feeds one numpy SeedSequence; its children give each module its own
    ``fw.rng``, the runtime (clock phases, transmit phases) and the channel.
    Module index m (0-based) has uid m + 1 (spec 2.1). With ``skip_idle_ticks``
    (default) a tick with nothing due for a module whose controller declares
    ``next_wake_tick`` is not run, and messages outside its ``listens_to`` are not
    delivered; ``False`` runs every tick and every callback (the reference the
    tests compare against: same results, bit for bit).
    """

    def __init__(
        self,
        controllers: Sequence[Controller],
        calibrations: Sequence[MotorCalibration],
        *,
        rows: int,
        cols: int,
        seed: int,
        params: FirmwareParams | None = None,
        channel_params: ChannelParams | None = None,
        channel: IRChannel | None = None,
        skip_idle_ticks: bool = True,
        compiled: bool | None = None,
    ):
        n = rows * cols
        if len(controllers) != n or len(calibrations) != n:
            raise ValueError(
                f"expected {n} controllers and calibrations for a {rows} x {cols} lattice, "
                f"got {len(controllers)} and {len(calibrations)}"
            )
        if len({id(c) for c in controllers}) != n:
            raise ValueError("controllers: each module needs its own controller instance")
        self.params = params = (params or FirmwareParams()).validate()
        self.n = n
        if channel is not None and channel_params is not None:
            raise ValueError("give the runtime an IR channel or its parameters, not both")
        streams = runtime_streams(seed, n)
        rt_rng = np.random.default_rng(streams.clocks)
        if channel is None:
            channel_rng = np.random.default_rng(streams.channel)
            channel = IRChannel(n, channel_params or ChannelParams(), channel_rng)
        self.channel = channel
        self._controllers = list(controllers)
        self._fws = [
            ModuleFirmware(
                m + 1,
                rows,
                cols,
                calibrations[m],
                np.random.default_rng(streams.modules[m]),
                params,
            )
            for m in range(n)
        ]
        period = params.tick_period_s
        # time of each module's first tick, in [0, period)
        self.tick_phase_s = rt_rng.uniform(0.0, period * (1.0 - 1e-9), n)
        rate = 1.0 + params.clock_rate_std * rt_rng.standard_normal(n)
        self.tick_period_s = period / rate  # (n,) each module's own tick period
        self._tx_due = [int(k) for k in rt_rng.integers(0, params.tx_period_ticks, n)]
        self._phase = [float(x) for x in self.tick_phase_s]
        self._period = [float(x) for x in self.tick_period_s]
        self._order = (
            sorted(range(n), key=lambda m: (self._phase[m], m))
            if params.clock_rate_std == 0.0
            else None
        )
        self.time_s = 0.0  # everything due at or before this time has run
        self._started = [False] * n
        self._inbox: list[list[tuple]] = [[] for _ in range(n)]
        self._tx_bytes: list[bytes | None] = [None] * n
        self._tx_offer: list[tuple[int, float] | None] = [None] * n  # (tick, time) of offer
        self._offers_m: list[int] = []
        self._offers_t: list[float] = []
        self._slot = -1
        self._slot_end_s = 0.0
        self._slot_times: list[float] = []  # the slot's ticks in time order: times ...
        self._slot_modules: list[int] = []  # ... and modules
        self._cursor = 0
        if self._order is not None:  # every slot's ticks: these phases plus k periods
            self._order_phase_s = np.array([self._phase[m] for m in self._order])
        # what duty_updates() needs to report only changes (the duties are the firmwares')
        self._duty_dirty: list[int] = []  # modules whose motors changed since the last report
        self._spin_ends: list[tuple[float, int]] = []  # heap of (spin-up end, module)
        self._duty_reported: list[tuple[int, int] | None] | None = None
        # Wake on due (issue 3): a controller with next_wake_tick(fw) promises that loop() is a
        # no-op before that tick, so ticks with no delivery and no transmit due are skipped.
        self._skip_idle_ticks = skip_idle_ticks  # False: every tick, every callback (reference)
        self._declares_wake = [
            skip_idle_ticks and hasattr(c, "next_wake_tick") for c in controllers
        ]
        self._wake = [-1] * n  # first tick at which loop() must run (-1: every tick)
        self._listens: list[frozenset[int] | None] = [None] * n  # sender IDs heard; None: all
        self._due = [-1] * n  # first tick to run: min(wake, transmit due); -1: every tick
        # kilolib's kilo_message_tx_success: called at the sender's next tick after its
        # message went on air, for controllers that define message_tx_success(fw)
        self._tx_success = [hasattr(c, "message_tx_success") for c in controllers]
        # a controller's own transmit period (a C program's kilo_tx_period), asked at each send
        self._tx_period_of = [getattr(type(c), "tx_period_ticks", None) for c in controllers]
        # message_rx_batch (a class's, never a wrapper's): a window's early deliveries to
        # all such modules in one call; their message_rx reads no firmware, keeps the wake
        self._rx_batch = [
            getattr(type(c), "message_rx_batch", None) if wake else None
            for c, wake in zip(controllers, self._declares_wake, strict=True)
        ]
        shared = set(self._rx_batch)
        self._rx_batch_all = shared.pop() if len(shared) == 1 else None  # every module's
        self._next_slot()
        # twin/c/runtime.c runs the ticks once every module has started, where it can
        # (compiled=None); False keeps them in Python, True requires it (an error says why)
        self._compiled: CompiledTicks | None = None
        why = unsupported(self) if compiled is not False else "compiled=False"
        if compiled and why is not None:
            raise RuntimeError(f"FirmwareRuntime(compiled=True): {why}")
        self._compile = why is None

    # --- accessors -----------------------------------------------------------------
    def firmware(self, index: int) -> ModuleFirmware:
        """The firmware of module ``index`` (0-based; uid = index + 1).

        Its fields are current; the compiled runtime hands the ticks back to Python
        (and takes them again after the next ``advance``), as the caller may change them.
        """
        self._leave_compiled()
        return self._fws[index]

    def controller(self, index: int) -> Controller:
        """The controller of module ``index`` (0-based)."""
        compiled = self._compiled
        if compiled is not None:  # its state is the compiled runtime's; its wake, here
            self._controllers[index].set_wake(int(compiled.arrays["wake"][index]))
        return self._controllers[index]

    @property
    def compiled(self) -> bool:
        """Whether twin/c/runtime.c runs the ticks now (after every module's first tick)."""
        return self._compiled is not None

    def _leave_compiled(self) -> None:
        """Back to the Python runtime, with the compiled runtime's state."""
        if self._compiled is not None:
            self._compiled.store(self)
            self._compiled = None

    def kilo_ticks(self) -> np.ndarray:
        """(n,) each module's tick counter."""
        if self._compiled is not None:
            return self._compiled.arrays["ticks"].copy()
        return np.array([fw.kilo_ticks for fw in self._fws], dtype=np.int64)

    def colors(self) -> np.ndarray:
        """(n, 3) LED colours, each channel 0..3."""
        return np.array([fw.color for fw in self._fws], dtype=np.int64)

    def duties(self, t_s: float) -> np.ndarray:
        """(n, 2) PWM duties (left, right) to apply at ``t_s`` (call after ``advance(t_s)``)."""
        if self._compiled is not None:
            return self._compiled.duties(t_s)
        return np.array([fw.duties_at(t_s) for fw in self._fws], dtype=np.int64)

    def duty_updates(self, t_s: float) -> list[tuple[int, int, int]]:
        """Modules whose ``duties(t_s)`` row differs from the last one reported here.

        ``(index, left, right)`` for each; every module the first time and after
        :meth:`reset_duty_updates`. Keeps the physics from copying 49 rows per step.
        """
        if self._compiled is not None:
            return self._compiled.duty_updates(t_s)
        ends = self._spin_ends
        if not self._duty_dirty and not (ends and ends[0][0] <= t_s) and self._duty_reported:
            return []  # nothing changed: most steps
        candidates, self._duty_dirty = self._duty_dirty, []
        while ends and ends[0][0] <= t_s:
            candidates.append(heapq.heappop(ends)[1])
        reported = self._duty_reported
        if reported is None:
            reported = self._duty_reported = [None] * self.n
            candidates = range(self.n)
        out = []
        fws = self._fws
        for m in candidates:
            duty = fws[m].duties_at(t_s)
            if duty != reported[m]:
                reported[m] = duty
                out.append((m, duty[0], duty[1]))
        return out

    def reset_duty_updates(self) -> None:
        """Make the next :meth:`duty_updates` report every module (after duties set elsewhere)."""
        if self._compiled is not None:
            self._compiled.reset_duty_updates()
        self._duty_reported = None

    # --- ARK -------------------------------------------------------------------------
    def send_ark(self, module_index: int, message: Mapping[str, Any]) -> None:
        """Queue an overhead message for module ``module_index``; its next tick delivers it."""
        if not 0 <= module_index < self.n:
            raise ValueError(f"module_index: must be in 0..{self.n - 1}, got {module_index}")
        compiled = self._compiled
        if compiled is not None:
            compiled.forget_delivered_arks()
            compiled.push_ark(module_index, message, self._controllers[module_index])
            return
        self._inbox[module_index].append((_ARK, dict(message)))

    def broadcast_ark(self, message: Mapping[str, Any]) -> None:
        """Queue an overhead message for every module (each gets its own copy)."""
        compiled = self._compiled
        if compiled is not None:
            compiled.forget_delivered_arks()
            for m, ctrl in enumerate(self._controllers):
                compiled.push_ark(m, message, ctrl)
            return
        for box in self._inbox:
            box.append((_ARK, dict(message)))

    # --- time ----------------------------------------------------------------------
    @property
    def slot_end_s(self) -> float:
        """End of the current channel window: ``advance`` to it or later needs positions."""
        if self._compiled is not None:
            return self._compiled.struct.slot_end_s
        return self._slot_end_s

    def advance(self, t_s: float, positions_xy_m: np.ndarray | None) -> None:
        """Run every tick due at or before ``t_s``; resolve the channel at each slot end.

        ``positions_xy_m`` (n, 2) may be None when ``t_s < slot_end_s`` (no slot ends).
        """
        if t_s < self.time_s:
            raise ValueError(f"t_s: {t_s} is before the runtime time {self.time_s}")
        if self._compiled is not None:
            self._compiled.advance(t_s, positions_xy_m, self.channel)
            self.time_s = t_s
            return
        fws, inbox, due = self._fws, self._inbox, self._due
        while True:
            times, modules, i = self._slot_times, self._slot_modules, self._cursor
            end = bisect.bisect_right(times, t_s, i)  # the ticks at or before t_s
            if end > i:
                for m, t in zip(modules[i:end], times[i:end], strict=True):
                    fw = fws[m]
                    if fw._ticks < due[m] and not inbox[m]:
                        fw._ticks += 1  # nothing due: the controller promised loop() is idle
                    else:
                        self._tick(m, t)
                self._cursor = end
            if t_s < self._slot_end_s:
                break
            if positions_xy_m is None:
                raise ValueError(f"positions_xy_m: needed to resolve the channel at t = {t_s}")
            self._resolve_slot(positions_xy_m)
            self._next_slot()
        self.time_s = t_s
        if self._compile and all(self._started):  # every module's setup has run: compile
            self._compiled = CompiledTicks(self)
            self._compiled.load(self)

    def step(self, t_s: float, positions: Callable[[], np.ndarray]) -> list[tuple[int, int, int]]:
        """:meth:`advance` to ``t_s`` then :meth:`duty_updates`: a co-simulation step's work.

        ``positions()`` gives the (n, 2) positions, called only when a window ends.
        """
        compiled = self._compiled
        if compiled is not None and t_s >= self.time_s:
            updates = compiled.step(t_s, positions, self.channel)
            self.time_s = t_s
            return updates
        self.advance(t_s, positions() if t_s >= self.slot_end_s else None)
        return self.duty_updates(t_s)

    def _next_slot(self) -> None:
        """Start the next window of ``tick_period_s``: list its ticks in time order."""
        self._slot += 1
        end = (self._slot + 1) * self.params.tick_period_s
        self._slot_end_s = end
        if self._order is not None:  # equal clocks: every module ticks once per slot
            # phase + k * period, as the general path computes it (one rounding each)
            self._slot_times = (self._order_phase_s + self._slot * self._period[0]).tolist()
            self._slot_modules = self._order
            self._cursor = 0
            return
        ticks = []
        for m, fw in enumerate(self._fws):
            k = fw.kilo_ticks
            t = self._phase[m] + k * self._period[m]
            while t < end:
                ticks.append((t, m))
                k += 1
                t = self._phase[m] + k * self._period[m]
        ticks.sort()
        self._slot_times = [t for t, _ in ticks]
        self._slot_modules = [m for _, m in ticks]
        self._cursor = 0

    def _tick(self, m: int, t: float) -> None:
        """Module m's tick at time t: setup, deliveries, loop, transmit offer, motors."""
        fw = self._fws[m]
        ctrl = self._controllers[m]
        k = fw._ticks
        fw.now_s = t
        wake = self._wake[m]
        if not self._started[m]:
            self._started[m] = True
            ctrl.setup(fw)
            wake = -1
            listens_to = getattr(ctrl, "listens_to", None) if self._skip_idle_ticks else None
            if listens_to is not None:
                self._listens[m] = frozenset(listens_to(fw))
        box = self._inbox[m]
        if box:
            self._inbox[m] = []
            for item in box:
                kind = item[0]
                if kind == _IR:
                    ctrl.message_rx(fw, item[1], item[2])
                elif kind == _ARK:
                    ctrl.ark_rx(fw, item[1])
                else:
                    ctrl.message_tx_success(fw)
            if self._declares_wake[m]:
                wake = ctrl.next_wake_tick(fw)
        if k >= wake:
            ctrl.loop(fw)
        if self._tx_offer[m] is None and k >= self._tx_due[m]:
            data = ctrl.message_tx(fw)
            if data is not None:
                if len(data) != MESSAGE_BYTES:
                    raise ValueError(
                        f"message_tx: expected {MESSAGE_BYTES} bytes, got {len(data)} "
                        f"(module uid {fw.uid})"
                    )
                # bytes as they are (a C program's carry their kilolib type along)
                self._tx_bytes[m] = data if isinstance(data, bytes) else bytes(data)
                self._tx_offer[m] = (k, t)
                self._offers_m.append(m)
                self._offers_t.append(t)
        if fw._motors_changed:
            fw._motors_changed = False
            self._duty_dirty.append(m)
            if fw._spin_end_s > t:
                heapq.heappush(self._spin_ends, (fw._spin_end_s, m))
        fw._ticks = k + 1
        if self._declares_wake[m]:
            self._wake[m] = ctrl.next_wake_tick(fw)
            self._update_due(m)

    def _update_due(self, m: int) -> None:
        """The first tick module m must run: its wake, or its transmit if one is due."""
        wake = self._wake[m]
        self._due[m] = wake if self._tx_offer[m] is not None else min(wake, self._tx_due[m])

    def _resolve_slot(self, positions_xy_m: np.ndarray) -> None:
        """Hand the slot's offers to the channel; queue deliveries; restart transmit clocks."""
        window = self.channel.step_lists(
            self._slot_end_s, self._offers_m, self._offers_t, positions_xy_m
        )
        sent_s, sent_t = window.sent_sender, window.sent_time_s
        senders, receivers, distances = window.sender, window.receiver, window.distance_mm
        self._offers_m = []
        self._offers_t = []
        period_ticks = self.params.tx_period_ticks
        for s, ts in zip(sent_s, sent_t, strict=True):
            offer_tick, offer_t = self._tx_offer[s]
            elapsed = math.floor((ts - offer_t) / self._period[s] + 1e-9)
            # kilolib resets tx_clock on success: next offer tx_period_ticks later
            own = self._tx_period_of[s]
            own = None if own is None else own(self._controllers[s])
            self._tx_due[s] = offer_tick + elapsed + (period_ticks if own is None else own)
            self._tx_offer[s] = None
            self._update_due(s)
            if self._tx_success[s]:
                self._inbox[s].append((_TX_OK,))
        if senders:  # deliveries come in reception-time order
            self._deliver(senders, receivers, distances)

    def _deliver(self, senders: list[int], receivers: list[int], distances: list[int]) -> None:
        """Queue each delivery for the receiver's next tick, or hand it over now.

        Now: to a started module whose controller declares ``next_wake_tick`` and has
        nothing queued, as its next tick would (that tick's kilo_ticks and time). Nothing
        else reaches the module between the window's end and that tick, so a controller
        that keeps ``message_rx`` to its own state ends up the same; its wake is asked
        once after the window's messages, and the tick runs only if something is due.
        """
        inbox, payload, early, started, listens = (
            self._inbox,
            self._tx_bytes,
            self._declares_wake,
            self._started,
            self._listens,
        )
        fws, controllers, rx_batch = self._fws, self._controllers, self._rx_batch
        batch = self._rx_batch_all
        if batch is not None and all(started) and not any(inbox):  # the usual window
            batch([controllers[r] for r in receivers], [payload[s] for s in senders], distances)
            return
        led_before: dict[int, tuple[int, int, int]] = {}  # modules handed messages now
        batched: dict[Any, tuple[list, list, list]] = {}  # message_rx_batch: its calls
        for s, r, d in zip(senders, receivers, distances, strict=True):
            batch = rx_batch[r]
            if batch is not None and started[r] and not inbox[r]:
                # now, all in one call; what listens_to leaves out message_rx ignores
                calls = batched.get(batch)
                if calls is None:
                    calls = batched[batch] = ([], [], [])
                calls[0].append(controllers[r])
                calls[1].append(payload[s])
                calls[2].append(d)
                continue
            heard = listens[r]
            if heard is not None and payload[s][0] not in heard:
                continue  # message_rx would ignore it (listens_to)
            if early[r] and started[r] and not inbox[r]:
                fw, ctrl = fws[r], controllers[r]
                led = led_before.get(r)
                if led is None:
                    led = led_before[r] = fw.color
                    fw.now_s = self._phase[r] + fw._ticks * self._period[r]  # that tick's time
                ctrl.message_rx(fw, payload[s], d)
                if fw._motors_changed or fw.color != led:
                    raise RuntimeError(
                        f"{type(ctrl).__name__}.message_rx set the motors or LED (module uid "
                        f"{fw.uid}): a controller that declares next_wake_tick must act in loop()"
                    )
            else:
                inbox[r].append((_IR, payload[s], d))
        for batch, (ctrls, data, dist) in batched.items():
            batch(ctrls, data, dist)
        for r in led_before:
            self._wake[r] = controllers[r].next_wake_tick(fws[r])
            self._update_due(r)

    # --- state -----------------------------------------------------------------------
    _STATE_FIELDS = (
        "channel",
        "_controllers",
        "_fws",
        "_tx_due",
        "time_s",
        "_started",
        "_inbox",
        "_tx_bytes",
        "_tx_offer",
        "_offers_m",
        "_offers_t",
        "_slot",
        "_slot_end_s",
        "_slot_times",
        "_slot_modules",
        "_cursor",
        "_wake",
        "_due",
        "_listens",
        "_duty_dirty",
        "_spin_ends",
        "_duty_reported",
    )

    def get_state(self) -> dict[str, Any]:
        """A picklable deep copy of everything that evolves (controllers, rngs, channel, queues)."""
        if self._compiled is not None:
            self._compiled.store(self)  # the fields, current; the compiled runtime goes on
        return copy.deepcopy({k: getattr(self, k) for k in self._STATE_FIELDS})

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore a state from :meth:`get_state` (which stays reusable)."""
        missing = [k for k in self._STATE_FIELDS if k not in state]
        if missing:
            raise ValueError(f"set_state: state lacks {missing}")
        restored = copy.deepcopy(dict(state))
        for k in self._STATE_FIELDS:
            setattr(self, k, restored[k])
        self._compiled = None  # compiled again from these fields at the next advance
