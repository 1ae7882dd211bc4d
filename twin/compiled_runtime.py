"""The firmware runtime's per-step work compiled (twin/c/runtime.c), for compiled controllers.

When every module runs a controller with a compiled interface (``rule-c``: its
``compiled_interface()``; a module's fault around it included), the firmware
runtime (twin/firmware.py) hands its ticks, deliveries and duty reports to
:class:`CompiledTicks`, equal to the Python runtime to the bit. The Python runtime
stays the reference and its
:class:`~kilotwin.twin.runtime_state.RuntimeState` the state's one form:
:meth:`CompiledTicks.load` takes its fields once every module has started,
:meth:`CompiledTicks.store` writes them back whenever somebody reads them
(``get_state``, ``firmware(m)``). Without a C compiler nothing changes.
"""

from __future__ import annotations

import ctypes
import functools
import heapq
import weakref
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from kilotwin.controllers.c_build import BASE_FLAGS, build_shared
from kilotwin.controllers.faults import FailedModule
from kilotwin.models import checks
from kilotwin.twin.channel import distances_into, kernel_error
from kilotwin.twin.module_firmware import FirmwareParams
from kilotwin.twin.runtime_state import ARK, IR, MESSAGE_BYTES, TX_OK, RuntimeState
from kilotwin.twin.tick_schedule import TickSchedule

INBOX_ROOM = 32  # items one module's inbox holds between two of its ticks (ARK + queued IR)
_ITEM_IR, _ITEM_ARK, _ITEM_TX_OK = 0, 1, 2
_INBOX_FULL, _SLOT_FULL = -1, -2
_CRASHED, _STEP_CRASHED = 2, -2  # rt_ticks' and rt_step's return when a program crashed
_KT_COLOR, _KT_FINISHED = 4, 16  # kilolib_twin.c's change bits runtime.c keeps for Python
_NEVER_TICK = 2**62  # a tick no run reaches (32 ticks a second: 4e9 years)
_E_ROOM = -4  # channel.h: the on-air list needs more room (nothing changed)

_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p


class _RtStruct(ctypes.Structure):
    """runtime.h's rt_t, field for field (change both together)."""

    _fields_ = [
        *[
            (name, _i64)
            for name in (
                "n",
                "inbox_cap",
                "tx_period_ticks",
                "slot",
                "cursor",
                "n_offers",
                "reported_valid",
                "n_dirty",
                "n_spin",
                "spin_cap",
                "error_module",
            )
        ],
        *[(name, _f64) for name in ("slot_period_s", "tick_period_s", "spinup_s", "slot_end_s")],
        *[(name, _ptr) for name in ("loop", "rx", "tx", "ark")],
        *[
            (name, _ptr)
            for name in (
                "states",
                "cal",
                "listens",
                "order",
                "order_phase_s",
                "slot_times_s",
                "ticks",
                "wake",
                "due",
                "tx_due",
                "offer_tick",
                "has_offer",
                "has_bytes",
                "left",
                "right",
                "rep_left",
                "rep_right",
                "now_s",
                "offer_t_s",
                "spin_start_s",
                "spin_end_s",
                "tx_bytes",
                "offers_m",
                "offers_t_s",
                "dirty",
                "in_candidates",
                "spin_t_s",
                "spin_m",
                "inbox_n",
                "inbox_kind",
                "inbox_a",
                "inbox_b",
                "inbox_ref",
                "inbox_payload",
                "out_m",
                "out_left",
                "out_right",
                "chan",
            )
        ],
        ("n_sent", _i64),
        ("n_offered", _i64),
        *[
            (name, _ptr)
            for name in ("own_wake", "has_fault", "fault_tick", "motors_off", "ir_off", "stopped")
        ],
        ("phase_s", _ptr),
        *[(name, _i64) for name in ("equal_clocks", "n_slot", "slot_cap")],
        *[(name, _ptr) for name in ("slot_m", "period_s", "slot_sort")],
        *[(name, _ptr) for name in ("progs", "is_prog", "tx_type", "inbox_type")],
        ("crashed", _i64),
        ("n_events", _i64),
        ("over_note", _ptr),
        ("drop_note", _ptr),
        ("lights_on", _i64),
        ("light", _ptr),
    ]


class _ProgStruct(ctypes.Structure):
    """runtime.h's rt_prog_t: one module's C program, field for field."""

    _fields_ = [
        *[
            (name, _ptr)
            for name in (
                "tick",
                "message_rx",
                "message_tx",
                "message_tx_success",
                "tx_period",
                "log_take",
                "log_over_rate",
                "set_light",
                "out",
            )
        ],
        *[
            (name, _i64)
            for name in ("events", "color", "bad_crc", "over_rate", "over_rate_noted", "light")
        ],
        ("log", _ptr),
        ("log_len", _i64),
        ("log_cap", _i64),
    ]


class _ChannelStruct(ctypes.Structure):
    """runtime.c's rt_channel_t: the addresses of a channel's kernel buffers."""

    _fields_ = [
        (name, _ptr)
        for name in (
            "state",
            "par",
            "pos",
            "range_m",
            "bitgen",
            "events",
            "sent_s",
            "sent_t",
            "air_s",
            "out",
            "ready",
            "reached",
            "kept_s",
            "kept_r",
            "kept_d",
            "kept_t",
            "diff",
            "dist",
            "noise",
            "bias",
            "gain",
            "est_par",
            "est",
        )  # fmt: skip
    ]

    @classmethod
    def of(cls, sc) -> _ChannelStruct:
        """The addresses of twin/channel.py's _Scratch ``sc`` (its state, its generator)."""
        out = cls()
        for name, _ in cls._fields_:
            array = sc.range if name == "range_m" else getattr(sc, name, None)
            if array is not None:
                setattr(out, name, array.ctypes.data)
        out.bitgen = sc.rng.bit_generator.ctypes.bit_generator.value
        return out


def _npyrandom() -> Path | None:
    """numpy's libnpyrandom.a (its distributions, for C code: docs numpy.random.c-api)."""
    path = Path(np.__file__).parent / "random" / "lib" / "libnpyrandom.a"
    return path if path.is_file() else None


def check_struct_sizes(sizes: Callable[[int], int], mirrors: Sequence[type], where: str) -> None:
    """Raise unless each ctypes mirror is as large as its C struct (``sizes(k)``: the C
    library's sizeof of the k-th): a field added on one side only."""
    sizes.argtypes, sizes.restype = [_i64], _i64
    for which, mirror in enumerate(mirrors):
        if sizes(which) != ctypes.sizeof(mirror):
            raise RuntimeError(
                f"{where}: {mirror.__name__} is {ctypes.sizeof(mirror)} bytes, its C struct "
                f"{sizes(which)}: change both together"
            )


@functools.cache
def _library() -> ctypes.CDLL | None:
    """twin/c/runtime.c with channel.c and numpy's libnpyrandom.a, compiled (cached by
    content) and loaded; None without a compiler or that library."""
    folder = Path(str(resources.files("kilotwin.twin") / "c"))
    npyrandom = _npyrandom()
    if npyrandom is None:
        return None
    sources = [folder / "runtime.c", folder / "channel.c", npyrandom]
    try:
        path = build_shared(
            "runtime",
            sources,
            [folder],
            [folder / "channel.h", folder / "runtime.h"],
            [*BASE_FLAGS],
            label=sources[0],
        )
        lib = ctypes.CDLL(str(path))
    except (checks.ParameterError, OSError):
        return None
    rt = ctypes.POINTER(_RtStruct)
    lib.rt_ticks.argtypes = [rt, _f64]
    lib.rt_ticks.restype = _i64
    lib.rt_resolve.argtypes = [rt, _i64, _ptr, _ptr, _i64, _ptr, _ptr, _ptr]
    lib.rt_resolve.restype = _i64
    lib.rt_push_item.argtypes = [rt, _i64, _i64, _i64, _i64, _i64, ctypes.c_char_p, _i64]
    lib.rt_push_item.restype = _i64
    lib.rt_free_logs.argtypes = [rt]
    lib.rt_free_logs.restype = None
    check_struct_sizes(lib.rt_struct_sizes, (_RtStruct, _ProgStruct), "twin/c/runtime.c")
    lib.rt_duty_updates.argtypes = [rt, _f64]
    lib.rt_duty_updates.restype = _i64
    lib.rt_step.argtypes = [rt, _f64]
    lib.rt_step.restype = _i64
    lib.rt_window_transmit.argtypes = [rt, _f64]
    lib.rt_window_transmit.restype = _i64
    lib.rt_window_resolve.argtypes = [rt, _i64]
    lib.rt_window_resolve.restype = _i64
    return lib


def compiled_parts(controller: Any) -> tuple[Any, FailedModule | None]:
    """The controller runtime.c runs for one module and the fault around it, if any.

    A :class:`FailedModule` has no compiled interface of its own (a wrapper is not a
    class); around one controller that has, runtime.c runs the controller and the
    fault's rules itself (its arrays ``has_fault`` ... ``stopped``).
    """
    if isinstance(controller, FailedModule):
        return controller.inner, controller
    return controller, None


def _free_logs(lib: ctypes.CDLL, struct: _RtStruct, progs: ctypes.Array) -> None:
    """Free the log memory runtime.c allocated for the programs of ``struct`` (``progs``
    is the array it points at, kept alive to here)."""
    lib.rt_free_logs(struct)


_PROGRAM_CALLS = (  # what runtime.c does in KilobotProgram's place
    "loop", "message_rx", "message_tx", "message_tx_success", "ark_rx", "tx_period_ticks",
    "_apply", "_report", "_take_log", "program_log", "compiled_took", "raise_crash",
)  # fmt: skip


def is_program(controller: Any) -> bool:
    """Whether runtime.c runs this controller as a Kilobot C program: its class has
    ``compiled_program`` (controllers/c_program.py) and overrides none of the calls
    runtime.c makes in its place (a subclass that records them stays in Python)."""
    cls = type(controller)
    owner = next((k for k in cls.__mro__ if "compiled_program" in k.__dict__), None)
    if owner is None:
        return False
    return all(getattr(cls, name) is getattr(owner, name) for name in _PROGRAM_CALLS)


def compiled_ticks_available() -> bool:
    """Whether twin/c/runtime.c builds here (a C compiler and numpy's libnpyrandom.a)."""
    return _library() is not None


class CompiledTicks:
    """runtime.c's state for one FirmwareRuntime: numpy arrays, and the struct naming them."""

    def __init__(
        self,
        controllers: Sequence[Any],
        params: FirmwareParams,
        schedule: TickSchedule,
        listens: Sequence[frozenset[int] | None],
    ):
        self.lib = _library()
        n, room = len(controllers), INBOX_ROOM
        self.n = n
        inners = [compiled_parts(c)[0] for c in controllers]
        self._is_prog = [is_program(c) for c in inners]
        plain = [c for c, prog in zip(inners, self._is_prog, strict=True) if not prog]
        hooks = type(plain[0]).compiled_interface() if plain else (None,) * 4
        loop, rx, tx, ark = hooks
        self._fws: Sequence[Any] = ()  # the runtime's, from load on
        self._ctrls: Sequence[Any] = ()
        z = functools.partial(np.zeros, dtype=np.int64)
        equal = schedule.order is not None
        # a slot's ticks: each module's at most floor(slot / period) + 1, and one of room
        # for the roundings of phase + k * period; once each with equal clocks
        slot_cap = (
            n if equal else sum(int(schedule.slot_period_s // p) + 2 for p in schedule.period_s)
        )
        self.arrays: dict[str, np.ndarray] = {
            "order": np.array(schedule.order if equal else range(n), dtype=np.int64),
            "order_phase_s": np.array(schedule.order_phase_s if equal else np.zeros(n), float),
            "slot_times_s": np.zeros(slot_cap),
            "slot_m": z(slot_cap),
            "slot_sort": np.zeros((slot_cap, 2)),  # rt_slot_tick_t: (double, int64_t) each
            "period_s": np.array(schedule.period_s, dtype=float),
            "cal": np.zeros(4 * n, np.uint8),
            "listens": np.zeros(32 * n, np.uint8),
            "tx_bytes": np.zeros(MESSAGE_BYTES * n, np.uint8),
            "inbox_payload": np.zeros(MESSAGE_BYTES * n * room, np.uint8),
            "spin_t_s": np.zeros(3 * n),
            "spin_m": z(3 * n),
        }
        for name in ("now_s", "offer_t_s", "spin_start_s", "spin_end_s", "offers_t_s", "phase_s"):
            self.arrays[name] = np.zeros(n)
        for name in (
            "ticks", "wake", "due", "tx_due", "offer_tick", "has_offer", "has_bytes",
            "left", "right", "rep_left", "rep_right", "offers_m", "dirty", "in_candidates",
            "inbox_n", "out_m", "out_left", "out_right",
            "own_wake", "has_fault", "fault_tick", "motors_off", "ir_off", "stopped",
        ):  # fmt: skip
            self.arrays[name] = z(n)
        for name in ("inbox_kind", "inbox_a", "inbox_b", "inbox_ref"):
            self.arrays[name] = z(n * room)
        self.arrays["is_prog"] = np.array(self._is_prog, dtype=np.int64)
        self.arrays["tx_type"] = np.full(n, -1, dtype=np.int64)  # -1: a plain controller's
        self.arrays["inbox_type"] = np.full(n * room, -1, dtype=np.int64)
        self.arrays["light"] = np.full(n, -1, dtype=np.int64)  # fw.ambient_light; -1: none
        self._states = (ctypes.c_void_p * n)()
        s = self.struct = _RtStruct()
        s.n, s.inbox_cap, s.spin_cap = n, room, 3 * n
        s.tx_period_ticks = params.tx_period_ticks
        s.slot_period_s, s.tick_period_s = params.tick_period_s, schedule.period_s[0]
        s.spinup_s = params.spinup_s
        s.equal_clocks, s.slot_cap = equal, slot_cap
        s.loop, s.rx, s.tx, s.ark = loop, rx, tx, ark
        s.states = ctypes.addressof(self._states)
        for name, array in self.arrays.items():
            setattr(s, name, array.ctypes.data)
        self.at = ctypes.byref(s)
        self._progs = self._prog_events = None
        if any(self._is_prog):
            self._bind_programs(s)
        a = self.arrays
        a["phase_s"][:] = schedule.phase_s
        self._out = (a["out_m"], a["out_left"], a["out_right"])
        self._offers_at = (a["offers_m"].ctypes.data, a["offers_t_s"].ctypes.data)
        self._arks: list[dict] = []  # the ARK messages queued in C, by their ref
        self._scratch = None  # the channel buffers self._chan names
        self._chan: _ChannelStruct | None = None
        for m in range(n):  # listens_to: sender IDs a queued delivery is kept for
            heard = listens[m]
            bits = np.zeros(256, np.uint8)
            bits[list(heard) if heard is not None else slice(None)] = 1
            a["listens"][32 * m : 32 * (m + 1)] = np.packbits(bits, bitorder="little")

    def _bind_programs(self, s: _RtStruct) -> None:
        """Room for each module's C program (rt_prog_t), the log's notes, and the log
        memory's release when this object goes."""
        from kilotwin.controllers.c_program import DROP_NOTE, OVER_RATE_NOTE

        progs = self._progs = (_ProgStruct * self.n)()
        words = ctypes.sizeof(_ProgStruct) // 8  # every field is 8 bytes: a numpy view
        flat = (_i64 * (words * self.n)).from_buffer(progs)
        self._prog_events = np.ctypeslib.as_array(flat).reshape(self.n, words)[
            :, _ProgStruct.events.offset // 8
        ]
        self._notes = (
            ctypes.create_string_buffer(OVER_RATE_NOTE.encode()),
            ctypes.create_string_buffer(DROP_NOTE.replace("{}", "%lu").encode()),
        )
        s.progs = ctypes.addressof(progs)
        s.over_note, s.drop_note = (ctypes.addressof(note) for note in self._notes)
        weakref.finalize(self, _free_logs, self.lib, s, progs)  # alive until then

    # --- the state between the Python runtime's fields and the arrays -----------------
    def load(self, state: RuntimeState, fws: Sequence[Any], ctrls: Sequence[Any]) -> None:
        """Take every evolving field of a runtime (all modules started)."""
        a, s, n = self.arrays, self.struct, self.n
        self._fws, self._ctrls = fws, ctrls
        for m, ctrl in enumerate(ctrls):
            if self._is_prog[m]:
                self._load_program(m, compiled_parts(ctrl)[0])
                continue
            state_at, cal = ctrl.compiled_module()
            self._states[m] = state_at
            a["cal"][4 * m : 4 * m + 4] = np.frombuffer(cal, np.uint8)
        a["ticks"][:] = [fw._ticks for fw in fws]
        a["left"][:] = [fw._left for fw in fws]
        a["right"][:] = [fw._right for fw in fws]
        a["now_s"][:] = [fw.now_s for fw in fws]
        a["spin_start_s"][:] = [fw._spin_start_s for fw in fws]
        a["spin_end_s"][:] = [fw._spin_end_s for fw in fws]
        a["wake"][:] = state.wake
        a["own_wake"][:] = state.wake
        self._load_faults(fws, ctrls)
        a["due"][:] = state.due
        a["tx_due"][:] = state.tx_due
        offers = state.tx_offer
        a["has_offer"][:] = [o is not None for o in offers]
        a["offer_tick"][:] = [0 if o is None else o[0] for o in offers]
        a["offer_t_s"][:] = [0.0 if o is None else o[1] for o in offers]
        a["has_bytes"][:] = [b is not None for b in state.tx_bytes]
        a["tx_type"][:] = [getattr(b, "type", -1) for b in state.tx_bytes]  # a program's
        a["tx_bytes"][:] = np.frombuffer(
            b"".join(b if b is not None else bytes(MESSAGE_BYTES) for b in state.tx_bytes),
            np.uint8,
        )
        k = len(state.offers_m)
        a["offers_m"][:k], a["offers_t_s"][:k], s.n_offers = state.offers_m, state.offers_t, k
        s.slot, s.cursor, s.slot_end_s = state.slot, state.cursor, state.slot_end_s
        k = s.n_slot = len(state.slot_times)
        a["slot_times_s"][:k], a["slot_m"][:k] = state.slot_times, state.slot_modules
        self._load_inbox(state.inbox, ctrls)
        if self._progs is not None:
            self._load_program_wakes(fws, ctrls)
        lights = [getattr(fw, "ambient_light", None) for fw in fws]
        a["light"][:] = [-1 if v is None else v for v in lights]
        s.lights_on = any(v is not None for v in lights)
        dirty = list(dict.fromkeys(state.duty_dirty))  # each once: the reports are the same
        a["in_candidates"][:] = 0
        a["in_candidates"][dirty] = 1
        a["dirty"][: len(dirty)], s.n_dirty = dirty, len(dirty)
        spins = state.spin_ends
        if len(spins) > 3 * n:
            raise RuntimeError(f"compiled runtime: {len(spins)} spin-ups waiting, room {3 * n}")
        a["spin_t_s"][: len(spins)] = [t for t, _ in spins]
        a["spin_m"][: len(spins)] = [m for _, m in spins]
        s.n_spin = len(spins)
        reported = state.duty_reported
        s.reported_valid = reported is not None
        if reported is not None:
            a["rep_left"][:] = [-1 if d is None else d[0] for d in reported]
            a["rep_right"][:] = [-1 if d is None else d[1] for d in reported]

    def _load_program(self, m: int, program: Any) -> None:
        """Module m's C program: its calls, and nothing taken yet."""
        p = self._progs[m]
        for name, address in program.compiled_program().items():
            setattr(p, name, address)
        p.events = p.color = p.bad_crc = p.over_rate = p.log_len = 0
        p.over_rate_noted = program._over_rate_noted
        p.light = program._light

    def _load_program_wakes(self, fws: Sequence[Any], ctrls: Sequence[Any]) -> None:
        """A program's wakes: its own (KilobotProgram._wake), the runtime's (its fault's
        start while the motors run, as runtime.c's fault_wake) and the first tick due (the
        Python runtime keeps -1 for both: a program's loop runs at every tick there)."""
        a = self.arrays
        for m, ctrl in enumerate(ctrls):
            if not self._is_prog[m]:
                continue
            inner, fault = compiled_parts(ctrl)
            own = wake = inner._wake
            if fault is not None and fault.motors_off and not fault.stopped:
                wake = min(wake, int(a["fault_tick"][m]))
            a["own_wake"][m], a["wake"][m] = own, wake
            a["due"][m] = wake if a["has_offer"][m] else min(wake, int(a["tx_due"][m]))

    def _load_faults(self, fws: Sequence[Any], ctrls: Sequence[Any]) -> None:
        """Each FailedModule's rules (controllers/faults.py), and its controller's own wake
        (the runtime's has the fault's start while the motors still run)."""
        a = self.arrays
        for name in ("has_fault", "fault_tick", "motors_off", "ir_off", "stopped"):
            a[name][:] = 0
        for m, ctrl in enumerate(ctrls):
            inner, fault = compiled_parts(ctrl)
            if fault is None:
                continue
            if not self._is_prog[m]:  # a program's: _load_program_wakes
                a["own_wake"][m] = inner.next_wake_tick(fws[m])
            # a fault past any tick a run reaches (after_s = 1e300) fits an int64 capped
            tick = min(fault.fault_tick(fws[m]), _NEVER_TICK)
            a["has_fault"][m], a["fault_tick"][m] = 1, tick
            a["motors_off"][m], a["ir_off"][m] = fault.motors_off, fault.ir_off
            a["stopped"][m] = fault.stopped

    def _load_inbox(self, inbox: list[list[tuple]], controllers: list) -> None:
        a = self.arrays
        self._arks = []
        a["inbox_n"][:] = 0
        for m, box in enumerate(inbox):
            for item in box:
                if item[0] == IR:
                    typed = getattr(item[1], "type", -1)  # a program's message
                    self._queue(m, _ITEM_IR, item[2], 0, -1, item[1], typed)
                elif item[0] == ARK:
                    self.push_ark(m, item[1], controllers[m])
                else:  # TX_OK: a program's message_tx_success
                    self._queue(m, _ITEM_TX_OK, 0, 0, -1, None, -1)

    def _queue(
        self, m: int, kind: int, a: int, b: int, ref: int, data: bytes | None, type: int
    ) -> None:
        """An item in module m's inbox (runtime.c's rt_push_item)."""
        if self.lib.rt_push_item(self.at, m, kind, a, b, ref, data, type) == _INBOX_FULL:
            raise RuntimeError(f"compiled runtime: module {m + 1}'s inbox is full")

    def store(self, state: RuntimeState, fws: Sequence[Any], ctrls: Sequence[Any]) -> None:
        """Write every evolving field back into a runtime's (the arrays stay valid)."""
        a, s, n = self.arrays, self.struct, self.n
        ticks, left, right = a["ticks"].tolist(), a["left"].tolist(), a["right"].tolist()
        now, start, end = a["now_s"].tolist(), a["spin_start_s"].tolist(), a["spin_end_s"].tolist()
        for m, fw in enumerate(fws):
            fw._ticks, fw._left, fw._right = ticks[m], left[m], right[m]
            fw.now_s, fw._spin_start_s, fw._spin_end_s = now[m], start[m], end[m]
        if s.lights_on:  # what set_lights handed over since, as the Python runtime keeps it
            for fw, value in zip(fws, a["light"].tolist(), strict=True):
                if value >= 0:
                    fw.ambient_light = value
        for m, (ctrl, fw) in enumerate(zip(ctrls, fws, strict=True)):
            self.store_controller(m, ctrl, fw)
        wake, due = a["wake"].tolist(), a["due"].tolist()
        for m in np.flatnonzero(a["is_prog"]).tolist():  # the Python runtime's for a program
            wake[m] = due[m] = -1
        state.wake, state.due, state.tx_due = wake, due, a["tx_due"].tolist()
        has, tick, t_s = a["has_offer"].tolist(), a["offer_tick"].tolist(), a["offer_t_s"].tolist()
        state.tx_offer = [(tick[m], t_s[m]) if has[m] else None for m in range(n)]
        raw, seen, types = a["tx_bytes"].tobytes(), a["has_bytes"].tolist(), a["tx_type"].tolist()
        state.tx_bytes = [
            self._message(raw[MESSAGE_BYTES * m : MESSAGE_BYTES * (m + 1)], types[m])
            if seen[m]
            else None
            for m in range(n)
        ]
        k = s.n_offers
        state.offers_m = a["offers_m"][:k].tolist()
        state.offers_t = a["offers_t_s"][:k].tolist()
        state.slot, state.cursor, state.slot_end_s = s.slot, s.cursor, s.slot_end_s
        k = s.n_slot
        state.slot_times = a["slot_times_s"][:k].tolist()
        if not s.equal_clocks:  # equal: the schedule's order, as TickSchedule lists it
            state.slot_modules = a["slot_m"][:k].tolist()
        state.inbox = [self._stored_box(m) for m in range(n)]
        state.duty_dirty = a["dirty"][: s.n_dirty].tolist()
        spins = list(
            zip(a["spin_t_s"][: s.n_spin].tolist(), a["spin_m"][: s.n_spin].tolist(), strict=True)
        )
        heapq.heapify(spins)
        state.spin_ends = spins
        if s.reported_valid:
            pairs = zip(a["rep_left"].tolist(), a["rep_right"].tolist(), strict=True)
            state.duty_reported = [None if x < 0 else (x, y) for x, y in pairs]
        else:
            state.duty_reported = None

    def store_controller(self, m: int, ctrl: Any, fw: Any) -> None:
        """Module m's controller as the arrays have it: its own wake (not the runtime's,
        which may be its fault's start) and its fault's stop; a program's LED, log and
        counts too. Its state is runtime.c's (a program's, its copy's own memory)."""
        inner, fault = compiled_parts(ctrl)
        a = self.arrays
        if self._is_prog[m]:
            self._take_program(m, inner, fw)
        else:
            inner.set_wake(int(a["own_wake"][m]))
        if fault is not None and a["stopped"][m] and not fault.stopped:
            fault.mark_stopped(fw)

    def _take_program(self, m: int, program: Any, fw: Any) -> None:
        """What module m's program did in C that Python has not taken: its LED (the
        tracker reads it), its log, main's return, its counts and its wake."""
        p = self._progs[m]
        events = p.events
        if events:
            p.events = 0
            self.struct.n_events -= 1
        if events & _KT_COLOR:
            c = p.color
            fw.set_color((c & 3, (c >> 2) & 3, (c >> 4) & 3))
        log = ctypes.string_at(p.log, p.log_len) if p.log_len else b""
        program.compiled_took(
            int(self.arrays["own_wake"][m]),
            log,
            bool(events & _KT_FINISHED),
            p.bad_crc,
            p.over_rate,
            bool(p.over_rate_noted),
            p.light,
        )
        p.log_len = p.bad_crc = p.over_rate = 0

    def take_events(self) -> None:
        """Every program's LED change, log and end since Python last looked (after each
        call into runtime.c that ran ticks; nothing to do where none happened)."""
        if not self.struct.n_events:
            return
        for m in np.flatnonzero(self._prog_events).tolist():
            self._take_program(m, compiled_parts(self._ctrls[m])[0], self._fws[m])
        self.struct.n_events = 0

    def raise_crash(self) -> None:
        """Raise the crash runtime.c stopped at (module error_module), with every
        program's changes up to it taken (its last call's log included)."""
        self.take_events()
        m = int(self.struct.error_module)
        program = compiled_parts(self._ctrls[m])[0]
        if self.struct.crashed == 2:
            raise MemoryError(f"compiled runtime: no memory left for module {m + 1}'s log")
        program.raise_crash()

    def _message(self, data: bytes, type: int) -> bytes:
        """A message's bytes as the Python runtime keeps them: a program's typed."""
        if type < 0:
            return data
        from kilotwin.controllers.c_program import TypedMessage

        return TypedMessage(data, type)

    def _stored_box(self, m: int) -> list[tuple]:
        a, room = self.arrays, INBOX_ROOM
        box: list[tuple] = []
        last_ref = -1  # a program's ARK message is one item per kilolib message
        for i in range(m * room, m * room + int(a["inbox_n"][m])):
            kind, ref = int(a["inbox_kind"][i]), int(a["inbox_ref"][i])
            if kind == _ITEM_IR:
                data = a["inbox_payload"][MESSAGE_BYTES * i : MESSAGE_BYTES * (i + 1)].tobytes()
                data = self._message(data, int(a["inbox_type"][i]))
                box.append((IR, data, int(a["inbox_a"][i])))
            elif kind == _ITEM_TX_OK:
                box.append((TX_OK,))
            elif not (self._is_prog[m] and ref == last_ref):
                box.append((ARK, dict(self._arks[ref])))
            last_ref = ref if kind == _ITEM_ARK else -1
        return box

    # --- the per-step calls -----------------------------------------------------------
    def advance(self, t_s: float, positions_xy_m: np.ndarray | None, channel) -> None:
        """FirmwareRuntime.advance: ticks at or before t_s; the channel at each slot end."""
        lib, at = self.lib, self.at
        while code := lib.rt_ticks(at, t_s):
            if code == _CRASHED:
                self.raise_crash()
            if positions_xy_m is None:
                raise ValueError(f"positions_xy_m: needed to resolve the channel at t = {t_s}")
            self._resolve(positions_xy_m, channel)
        self.take_events()

    def step(self, t_s: float, positions: Callable[[], np.ndarray], channel) -> list:
        """``advance`` then ``duty_updates`` (mostly one C call); ``positions()`` is read
        only when a window ends."""
        lib, at = self.lib, self.at
        k = lib.rt_step(at, t_s)
        while k < 0:
            if k == _STEP_CRASHED:
                self.raise_crash()
            self._resolve(positions(), channel)
            k = lib.rt_step(at, t_s)
        self.take_events()
        if not k:
            return []
        m, left, right = (x[:k].tolist() for x in self._out)
        return list(zip(m, left, right, strict=True))

    def _resolve(self, positions_xy_m: np.ndarray, channel) -> None:
        """The window that ends now: the channel (two calls around numpy's distances), then
        runtime.c's deliveries and the next slot."""
        s, lib, at = self.struct, self.lib, self.at
        t_end, offered = s.slot_end_s, s.n_offers
        if not offered and not channel._cbusy:  # nothing on air: the channel has no work
            channel.time_s = t_end
            code = lib.rt_resolve(at, 0, None, None, 0, None, None, None)
        else:
            sc = channel.window_buffers(positions_xy_m)
            self._bind_channel(sc)
            t0 = channel.time_s
            while (rows := lib.rt_window_transmit(at, t0)) == _E_ROOM:
                self._bind_channel(channel.grow(positions_xy_m))  # more room on air
            if rows < 0:
                raise kernel_error(rows, self.n, t0, t_end)
            sc = self._scratch
            if rows:  # the reference's distances of the differences, to the bit
                size = rows * self.n
                distances_into(sc.diff[:size], sc.dist[:size])
            code = lib.rt_window_resolve(at, rows > 0)
            channel.account(offered, t_end)
        if code == _INBOX_FULL:
            raise RuntimeError(f"compiled runtime: module {s.error_module + 1}'s inbox is full")
        if code == _SLOT_FULL:  # slot_cap is a bound: a bug if it ever shows
            raise RuntimeError(
                f"compiled runtime: module {s.error_module + 1}'s slot ticks overflow"
            )

    def _bind_channel(self, sc) -> None:
        """Point runtime.c at the channel buffers ``sc`` (new after a restore or a grow)."""
        if sc is not self._scratch:
            self._scratch, self._chan = sc, _ChannelStruct.of(sc)
            self.struct.chan = ctypes.addressof(self._chan)

    def duty_updates(self, t_s: float) -> list[tuple[int, int, int]]:
        """FirmwareRuntime.duty_updates (the same list, in the same order)."""
        k = self.lib.rt_duty_updates(self.at, t_s)
        if not k:
            return []
        m, left, right = (x[:k].tolist() for x in self._out)
        return list(zip(m, left, right, strict=True))

    def reset_duty_updates(self) -> None:
        self.struct.reported_valid = 0

    def duties(self, t_s: float) -> np.ndarray:
        """(n, 2) duties at t_s, as ModuleFirmware.duties_at gives them."""
        a = self.arrays
        spinning = (a["spin_start_s"] <= t_s) & (t_s < a["spin_end_s"])
        duties = np.stack([a["left"], a["right"]], axis=1)
        duties[spinning] = 255  # SPINUP_DUTY
        return duties

    def set_lights(self, readings: Sequence[int]) -> None:
        """Each module's light reading from now on (FirmwareRuntime.set_lights)."""
        self.arrays["light"][:] = readings
        self.struct.lights_on = 1

    def push_ark(self, m: int, message: dict[str, Any], controller) -> None:
        """Queue an ARK message for module m (its controller turns it into codes now; a C
        program's, into kilolib's ARK messages: encode_ark, one item each)."""
        self._arks.append(dict(message))
        ref = len(self._arks) - 1
        if self._is_prog[m]:
            from kilotwin.controllers.c_program import MESSAGE_ARK, encode_ark

            items = encode_ark(message, self._fws[m].uid)
            for data in items:
                self._queue(m, _ITEM_ARK, 1, 0, ref, data, MESSAGE_ARK)
            if not items:  # nothing to hand over; a fault still stops the motors there
                self._queue(m, _ITEM_ARK, 0, 0, ref, None, MESSAGE_ARK)
            return
        target, deform = controller.ark_codes(message)  # rc_ark's codes
        self._queue(m, _ITEM_ARK, target, deform, ref, None, -1)

    def forget_delivered_arks(self) -> None:
        """Drop the ARK messages every module has taken (keeps the list short)."""
        if self._arks and not self.arrays["inbox_n"].any():
            self._arks = []

    @property
    def slot_end_s(self) -> float:
        return self.struct.slot_end_s
