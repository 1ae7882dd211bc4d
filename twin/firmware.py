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
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kilotwin.controllers.base import Controller, abilities
from kilotwin.twin.channel import ChannelParams, IRChannel
from kilotwin.twin.compiled_runtime import (
    CompiledTicks,
    compiled_parts,
    compiled_ticks_available,
    is_program,
)
from kilotwin.twin.duty_reports import duty_updates, note_motors
from kilotwin.twin.module_firmware import FirmwareParams, ModuleFirmware, MotorCalibration
from kilotwin.twin.runtime_state import ARK, IR, MESSAGE_BYTES, TX_OK, RuntimeState
from kilotwin.twin.scenario import AMBIENT_LIGHT_MAX
from kilotwin.twin.tick_schedule import TickSchedule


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

    Its parts, one job each: :class:`TickSchedule` (when each module ticks),
    :class:`RuntimeState` (what ticking changes), twin/duty_reports.py (what the
    physics must copy), :class:`CompiledTicks` (the same ticks in C); this class
    runs the ticks and the channel's deliveries between them.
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
        self._colors_seen: list | None = None  # the LED colours last turned into an array
        self._colors = np.zeros((n, 3), dtype=np.int64)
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
        self.schedule = TickSchedule.draw(n, params, rt_rng)
        tx_due = [int(k) for k in rt_rng.integers(0, params.tx_period_ticks, n)]
        self.state = RuntimeState.start(tx_due)
        # What each controller offers (controllers.base.abilities), read once. Wake on due
        # (issue 3): one with next_wake_tick promises that loop() is a no-op before that
        # tick, so ticks with no delivery and no transmit due are skipped.
        able = [abilities(c) for c in controllers]
        self._skip_idle_ticks = skip_idle_ticks  # False: every tick, every callback (reference)
        self._declares_wake = [skip_idle_ticks and a.wakes_on_schedule for a in able]
        self._listens_selectively = [skip_idle_ticks and a.listens_selectively for a in able]
        # kilolib's kilo_message_tx_success: at the sender's next tick after its message
        # went on air, for controllers that define message_tx_success(fw)
        self._tx_success = [a.tx_success for a in able]
        # a controller's own transmit period (a C program's kilo_tx_period), asked at each send
        self._own_tx_period = [a.tx_period for a in able]
        # message_rx_batch (a class's, never a wrapper's): a window's early deliveries to
        # all such modules in one call; their message_rx reads no firmware, keeps the wake
        self._rx_batch = [
            a.rx_batch if wake else None for a, wake in zip(able, self._declares_wake, strict=True)
        ]
        shared = set(self._rx_batch)
        self._rx_batch_all = shared.pop() if len(shared) == 1 else None  # every module's
        # runtime.c calls the compiled interface of each module's controller, or its C
        # program's calls, around which it runs a FailedModule's rules itself (a wrapper
        # has no compiled interface)
        inners = [compiled_parts(c)[0] for c in controllers]
        self._programs = [is_program(c) for c in inners]
        self._compiled_interface = {
            abilities(c).compiled_interface
            for c, prog in zip(inners, self._programs, strict=True)
            if not prog
        }
        self.schedule.next_slot(self.state, self._fws)
        # twin/c/runtime.c runs the ticks once every module has started, where it can
        # (compiled=None); False keeps them in Python, True requires it (an error says why)
        self._compiled: CompiledTicks | None = None
        why = self.compiled_unsupported() if compiled is not False else "compiled=False"
        if compiled and why is not None:
            raise RuntimeError(f"FirmwareRuntime(compiled=True): {why}")
        self._compile = why is None

    def compiled_unsupported(self) -> str | None:
        """Why this runtime cannot run its ticks in C (None when it can), in a few words."""
        hooks = self._compiled_interface
        if None in hooks or len(hooks) > 1:
            return "not every module runs the same compiled controller or a C program"
        if not self._skip_idle_ticks:
            return "skip_idle_ticks=False (the reference runs every tick in Python)"
        if self.params.spinup_s > min(self.schedule.period_s):
            return "spin-up longer than a tick"
        if not self.channel.compiled:
            return "the IR channel runs in Python"
        plain = [not prog for prog in self._programs]
        if any(tx and p for tx, p in zip(self._tx_success, plain, strict=True)):
            return "message_tx_success in a controller that is not a C program"
        if self.n > 255 and any(plain):  # their messages carry the sender's ID in one byte
            return "more than 255 modules, not all of them C programs"
        if not compiled_ticks_available():
            return "no C compiler for twin/c/runtime.c, or no numpy libnpyrandom.a"
        return None

    # --- accessors -----------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Everything due at or before this time has run."""
        return self.state.time_s

    @property
    def tick_phase_s(self) -> np.ndarray:
        """(n,) each module's first tick, in [0, tick_period_s)."""
        return self.schedule.tick_phase_s

    @property
    def tick_period_s(self) -> np.ndarray:
        """(n,) each module's own tick period."""
        return self.schedule.tick_period_s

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
            compiled.store_controller(index, self._controllers[index], self._fws[index])
        return self._controllers[index]

    @property
    def compiled(self) -> bool:
        """Whether twin/c/runtime.c runs the ticks now (after every module's first tick)."""
        return self._compiled is not None

    def _leave_compiled(self) -> None:
        """Back to the Python runtime, with the compiled runtime's state."""
        if self._compiled is not None:
            self._compiled.store(self.state, self._fws, self._controllers)
            self._compiled = None

    def kilo_ticks(self) -> np.ndarray:
        """(n,) each module's tick counter."""
        if self._compiled is not None:
            return self._compiled.arrays["ticks"].copy()
        return np.array([fw.kilo_ticks for fw in self._fws], dtype=np.int64)

    def colors(self) -> np.ndarray:
        """(n, 3) LED colours, each channel 0..3 (a new array; built again only when a
        colour changed: the tracker asks at every sample, and LEDs seldom change)."""
        now = [fw.color for fw in self._fws]
        if now != self._colors_seen:
            self._colors_seen, self._colors = now, np.array(now, dtype=np.int64)
        return self._colors.copy()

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
        return duty_updates(self.state, self._fws, t_s)

    def reset_duty_updates(self) -> None:
        """Make the next :meth:`duty_updates` report every module (after duties set elsewhere)."""
        if self._compiled is not None:
            self._compiled.reset_duty_updates()
        self.state.duty_reported = None

    def set_lights(self, readings: Sequence[int]) -> None:
        """Each module's light sensor reading (0..1023) from now on: what its C program's
        get_ambientlight() returns from its next tick (``fw.ambient_light``)."""
        values = np.asarray(readings)  # one check for all (a Trial calls it every step)
        if values.shape != (self.n,):
            raise ValueError(f"readings: expected {self.n}, got shape {values.shape}")
        wrong = values.dtype.kind not in "iu" or any(type(r) is bool for r in readings)
        if wrong or values.min() < 0 or values.max() > AMBIENT_LIGHT_MAX:
            # runtime.c takes -1 for "none": the two runtimes would differ
            raise ValueError(f"readings: expected ints in 0..{AMBIENT_LIGHT_MAX}, got {readings!r}")
        if self._compiled is not None:
            self._compiled.set_lights(values)
            return
        for fw, value in zip(self._fws, values.tolist(), strict=True):
            fw.ambient_light = value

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
        self.state.inbox[module_index].append((ARK, dict(message)))

    def broadcast_ark(self, message: Mapping[str, Any]) -> None:
        """Queue an overhead message for every module (each gets its own copy)."""
        compiled = self._compiled
        if compiled is not None:
            compiled.forget_delivered_arks()
            for m, ctrl in enumerate(self._controllers):
                compiled.push_ark(m, message, ctrl)
            return
        for box in self.state.inbox:
            box.append((ARK, dict(message)))

    # --- time ----------------------------------------------------------------------
    @property
    def slot_end_s(self) -> float:
        """End of the current channel window: ``advance`` to it or later needs positions."""
        if self._compiled is not None:
            return self._compiled.struct.slot_end_s
        return self.state.slot_end_s

    def advance(self, t_s: float, positions_xy_m: np.ndarray | None) -> None:
        """Run every tick due at or before ``t_s``; resolve the channel at each slot end.

        ``positions_xy_m`` (n, 2) may be None when ``t_s < slot_end_s`` (no slot ends).
        """
        st = self.state
        if t_s < st.time_s:
            raise ValueError(f"t_s: {t_s} is before the runtime time {st.time_s}")
        if self._compiled is not None:
            self._compiled.advance(t_s, positions_xy_m, self.channel)
            st.time_s = t_s
            return
        fws, inbox, due = self._fws, st.inbox, st.due
        while True:
            times, modules, i = st.slot_times, st.slot_modules, st.cursor
            end = bisect.bisect_right(times, t_s, i)  # the ticks at or before t_s
            if end > i:
                for m, t in zip(modules[i:end], times[i:end], strict=True):
                    fw = fws[m]
                    if fw._ticks < due[m] and not inbox[m]:
                        fw._ticks += 1  # nothing due: the controller promised loop() is idle
                    else:
                        self._tick(m, t)
                st.cursor = end
            if t_s < st.slot_end_s:
                break
            if positions_xy_m is None:
                raise ValueError(f"positions_xy_m: needed to resolve the channel at t = {t_s}")
            self._resolve_slot(positions_xy_m)
            self.schedule.next_slot(st, fws)
        st.time_s = t_s
        if self._compile and all(st.started):  # every module's setup has run: compile
            self._compiled = CompiledTicks(
                self._controllers, self.params, self.schedule, st.listens
            )
            self._compiled.load(st, self._fws, self._controllers)

    def step(self, t_s: float, positions: Callable[[], np.ndarray]) -> list[tuple[int, int, int]]:
        """:meth:`advance` to ``t_s`` then :meth:`duty_updates`: a co-simulation step's work.

        ``positions()`` gives the (n, 2) positions, called only when a window ends.
        """
        compiled = self._compiled
        if compiled is not None and t_s >= self.state.time_s:
            updates = compiled.step(t_s, positions, self.channel)
            self.state.time_s = t_s
            return updates
        self.advance(t_s, positions() if t_s >= self.slot_end_s else None)
        return self.duty_updates(t_s)

    def _tick(self, m: int, t: float) -> None:
        """Module m's tick at time t: setup, deliveries, loop, transmit offer, motors."""
        st = self.state
        fw = self._fws[m]
        ctrl = self._controllers[m]
        k = fw._ticks
        fw.now_s = t
        wake = st.wake[m]
        if not st.started[m]:
            st.started[m] = True
            ctrl.setup(fw)
            wake = -1
            if self._listens_selectively[m]:
                heard = ctrl.listens_to(fw)
                st.listens[m] = None if heard is None else frozenset(heard)
        box = st.inbox[m]
        if box:
            st.inbox[m] = []
            for item in box:
                kind = item[0]
                if kind == IR:
                    ctrl.message_rx(fw, item[1], item[2])
                elif kind == ARK:
                    ctrl.ark_rx(fw, item[1])
                else:
                    ctrl.message_tx_success(fw)
            if self._declares_wake[m]:
                wake = ctrl.next_wake_tick(fw)
        if k >= wake:
            ctrl.loop(fw)
        if st.tx_offer[m] is None and k >= st.tx_due[m]:
            data = ctrl.message_tx(fw)
            if data is not None:
                if len(data) != MESSAGE_BYTES:
                    raise ValueError(
                        f"message_tx: expected {MESSAGE_BYTES} bytes, got {len(data)} "
                        f"(module uid {fw.uid})"
                    )
                # bytes as they are (a C program's carry their kilolib type along)
                st.tx_bytes[m] = data if isinstance(data, bytes) else bytes(data)
                st.tx_offer[m] = (k, t)
                st.offers_m.append(m)
                st.offers_t.append(t)
        note_motors(st, m, fw, t)
        fw._ticks = k + 1
        if self._declares_wake[m]:
            st.wake[m] = ctrl.next_wake_tick(fw)
            self._update_due(m)

    def _update_due(self, m: int) -> None:
        """The first tick module m must run: its wake, or its transmit if one is due."""
        st = self.state
        wake = st.wake[m]
        st.due[m] = wake if st.tx_offer[m] is not None else min(wake, st.tx_due[m])

    def _resolve_slot(self, positions_xy_m: np.ndarray) -> None:
        """Hand the slot's offers to the channel; queue deliveries; restart transmit clocks."""
        st = self.state
        window = self.channel.step_lists(st.slot_end_s, st.offers_m, st.offers_t, positions_xy_m)
        sent_s, sent_t = window.sent_sender, window.sent_time_s
        senders, receivers, distances = window.sender, window.receiver, window.distance_mm
        st.offers_m = []
        st.offers_t = []
        period_ticks = self.params.tx_period_ticks
        period = self.schedule.period_s
        for s, ts in zip(sent_s, sent_t, strict=True):
            offer_tick, offer_t = st.tx_offer[s]
            elapsed = math.floor((ts - offer_t) / period[s] + 1e-9)
            # kilolib resets tx_clock on success: next offer tx_period_ticks later
            own = self._controllers[s].tx_period_ticks() if self._own_tx_period[s] else None
            st.tx_due[s] = offer_tick + elapsed + (period_ticks if own is None else own)
            st.tx_offer[s] = None
            self._update_due(s)
            if self._tx_success[s]:
                st.inbox[s].append((TX_OK,))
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
        st = self.state
        inbox, payload, early, started, listens = (
            st.inbox,
            st.tx_bytes,
            self._declares_wake,
            st.started,
            st.listens,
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
                    fw.now_s = self.schedule.tick_time_s(r, fw._ticks)  # that tick's time
                ctrl.message_rx(fw, payload[s], d)
                if fw._motors_changed or fw.color != led:
                    raise RuntimeError(
                        f"{type(ctrl).__name__}.message_rx set the motors or LED (module uid "
                        f"{fw.uid}): a controller that declares next_wake_tick must act in loop()"
                    )
            else:
                inbox[r].append((IR, payload[s], d))
        for batch, (ctrls, data, dist) in batched.items():
            batch(ctrls, data, dist)
        for r in led_before:
            st.wake[r] = controllers[r].next_wake_tick(fws[r])
            self._update_due(r)

    # --- state -----------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """A picklable deep copy of everything that evolves (controllers, rngs, channel, queues)."""
        if self._compiled is not None:  # the fields, current; the compiled runtime goes on
            self._compiled.store(self.state, self._fws, self._controllers)
        return copy.deepcopy(
            {
                "channel": self.channel,
                "controllers": self._controllers,
                "firmware": self._fws,
                "runtime": self.state,
            }
        )

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore a state from :meth:`get_state` (which stays reusable)."""
        missing = [k for k in ("channel", "controllers", "firmware", "runtime") if k not in state]
        if missing:
            raise ValueError(f"set_state: state lacks {missing}")
        restored = copy.deepcopy(dict(state))
        self.channel = restored["channel"]
        self._controllers = restored["controllers"]
        self._fws = restored["firmware"]
        self.state = restored["runtime"]
        self._compiled = None  # compiled again from these fields at the next advance
