"""A Kilobot C program as a controller: each module runs its own copy of the compiled program.

The program (its own ``main()``, globals and blocking ``delay()``) is compiled
with the twin's kilolib (controllers/c_build.py) and every module loads a private
copy of the shared object, so globals are per module; ``main`` runs as a
coroutine on the module's own stack (controllers/kilolib/kilolib_twin.c). This
class forwards the runtime's calls to the C side and hands what the program set
(motors, LED, log) back to the module's firmware. docs/kilolib.md.
"""

from __future__ import annotations

import copy
import ctypes
import functools
import os
import re
import shutil
import signal
import tempfile
import uuid
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from kilotwin.controllers.base import Controller, ControllerInfo, Firmware, register
from kilotwin.controllers.c_build import (
    BASE_FLAGS,
    build_program,
    build_shared,
    check_memory,
    kilolib_dir,
    program_label,
)
from kilotwin.controllers.program_params import program_params_problems
from kilotwin.models import checks

# the change mask every kt_* call returns (kilolib_twin.c)
_MOTORS, _SPINUP, _COLOR, _LOG, _FINISHED, _CRASHED = 1, 2, 4, 8, 16, 32
MESSAGE_NORMAL, MESSAGE_ARK = 0x00, 0x7E  # kilolib.h message types
LOG_BYTES_PER_S = 4096  # a module's printf cap per second of its clock (kilolib_twin.c)
# the log's notes, as KilobotProgram._take_log and twin/c/runtime.c's take_log write them
DROP_NOTE = "[kilotwin: {} bytes of log dropped, buffer full]\n"
OVER_RATE_NOTE = (
    f"[kilotwin: printf over {LOG_BYTES_PER_S} bytes per second of the module's clock: the "
    "calls over it are dropped (docs/kilolib.md)]\n"
)
ARK_BROADCAST_UID = 0xFFFF
# ARK message kinds (data[2]) and the value byte (data[3]) of each: docs/kilolib.md
ARK_KINDS: dict[str, tuple[int, dict[Any, int]]] = {
    "target": (1, {"left": 0, "right": 1, "forward": 2}),  # forward: an FMU host's "straight"
    "deform": (2, {False: 0, True: 1}),
}
_ADDRESSED = frozenset({"target"})  # the ARK sends these to one module; others go to all


class _Out(ctypes.Structure):
    _fields_ = [("left", ctypes.c_uint8), ("right", ctypes.c_uint8), ("color", ctypes.c_uint8)]


# kilolib_twin.c's KT_STOP_* kinds of kt_crash (above a fault's signal number, 1..64)
_EXIT, _UEXIT, _QEXIT, _ABORT, _RAISE, _SLEEP = 1, 2, 3, 4, 5, 6
_SLEEPS = {1: "sleep", 2: "usleep", 3: "nanosleep", 4: "clock_nanosleep", 5: "pause"}
_SLEEPS[6] = "sigsuspend"


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


_ASAN_KIND = re.compile(r"ERROR: AddressSanitizer: ([\w-]+)")
_ASAN_ACCESS = re.compile(r"\b(READ|WRITE) of size (\d+)")
_ASAN_FRAME = re.compile(r"#\d+ 0x[0-9a-f]+ in (\S+) (\S+?):(\d+)")
_ASAN_GLOBAL = re.compile(r"of global variable '([^']+)' defined in '([^']+)'")


def asan_summary(report: str) -> str | None:
    """One line from an AddressSanitizer report: the error, the access, the first frame
    with a source line (function, file:line) and the global it ran past; None if none."""
    kind = _ASAN_KIND.search(report)
    if kind is None:
        return None
    parts = [kind.group(1)]
    access = _ASAN_ACCESS.search(report)
    if access:
        parts.append(f"{access.group(1).lower()} of {access.group(2)} bytes")
    frame = _ASAN_FRAME.search(report)
    if frame:
        parts.append(f"in {frame.group(1)} at {Path(frame.group(2)).name}:{frame.group(3)}")
    where = _ASAN_GLOBAL.search(report)
    if where:
        parts.append(f"past global '{where.group(1)}' ({where.group(2)})")
    return " ".join(parts)


def crash_cause(code: int, budget_s: float, report: str = "") -> tuple[str, str | None]:
    """(what the program did, the signal's name or None) for kilolib_twin.c's kt_crash;
    ``report``: AddressSanitizer's, under --check-memory."""
    kind, value = code >> 8, code & 0xFF
    memory = asan_summary(report) if report else None
    if memory is not None:
        return f"made a memory error (AddressSanitizer: {memory})", "SIGABRT"
    if kind == 0 and value == signal.SIGVTALRM:
        what = f"ran {budget_s:g} s of CPU in one call without waiting (a loop without delay()?)"
        return what, "SIGVTALRM"
    if kind == 0:
        return f"crashed ({_signal_name(value)})", _signal_name(value)
    if kind == _EXIT:
        return f"called exit({value})", None
    if kind == _UEXIT:
        return f"called _exit({value})", None
    if kind == _QEXIT:
        return f"called quick_exit({value})", None
    if kind == _ABORT:
        return "crashed (SIGABRT): called abort()", "SIGABRT"
    if kind == _RAISE:
        name = _signal_name(value)
        return f"raised {name} against its own process (stopped before it was sent)", name
    if kind == _SLEEP:
        return (
            f"called {_SLEEPS.get(value, 'a sleep')}(), which waits in real time (use delay())",
            None,
        )
    return f"stopped (code {code:#x})", None


class ProgramCrashed(RuntimeError):
    """A module's program crashed (a fault signal), ran its CPU budget in one call, or
    tried to end or signal the process (exit, abort, raise, ...: stopped before it could)."""

    def __init__(self, uid: int, program: str, code: int, budget_s: float, report: str = ""):
        self.module_id = uid
        self.what, self.signal = crash_cause(code, budget_s, report)
        super().__init__(f"module {uid}: program {program} {self.what}")


class _Guard(ctypes.Structure):  # kt_guard.c's kt_guard_t
    _fields_ = [
        ("current", ctypes.c_void_p),
        ("budget_us", ctypes.c_long),
        ("timer", ctypes.c_void_p),
    ]


@functools.cache
def _guard_lib() -> ctypes.CDLL:
    """kt_guard.c, loaded once per process: the signal handlers shared by every copy."""
    src = kilolib_dir() / "kt_guard.c"
    path = build_shared("kt_guard", [src], [], [], [*BASE_FLAGS, "-U_FORTIFY_SOURCE"], src)
    lib = ctypes.CDLL(str(path))
    lib.kt_guard_thread.restype = ctypes.POINTER(_Guard)
    lib.kt_guard_asan_report.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    lib.kt_guard_asan_report.restype = ctypes.c_size_t
    if check_memory() and not lib.kt_guard_asan():
        raise RuntimeError("--check-memory: AddressSanitizer's runtime is not loaded")
    return lib


def _asan_report() -> str:
    """AddressSanitizer's last report (kt_guard.c), emptied; "" when there is none."""
    if not check_memory():
        return ""
    buf = ctypes.create_string_buffer(16384)
    n = _guard_lib().kt_guard_asan_report(buf, len(buf))
    return buf.raw[:n].decode("utf-8", errors="replace")


def load_private_copy(shared_object: Path) -> ctypes.CDLL:
    """The shared object loaded under a fresh file name: its own globals and state.

    The dynamic loader shares an object loaded twice from one file, so each module
    loads its own copy; the copy's name is unlinked at once (the mapping stays).
    """
    folder = tempfile.mkdtemp(prefix=f"kilotwin-program-{os.getpid()}-")  # c_source: orphans
    path = os.path.join(folder, shared_object.name)
    keep = check_memory()  # AddressSanitizer reads the file for the report's source lines
    try:
        shutil.copyfile(shared_object, path)
        lib = ctypes.CDLL(path, mode=os.RTLD_NOW | os.RTLD_LOCAL)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    if not keep:
        shutil.rmtree(folder, ignore_errors=True)
    lib.kt_init.argtypes = [ctypes.c_uint16, *[ctypes.c_uint8] * 4] + [
        ctypes.c_uint32,
        ctypes.c_uint64,
        ctypes.c_uint32,
        ctypes.c_void_p,
    ]
    lib.kt_crash_signal.restype = ctypes.c_int
    lib.kt_init.restype = ctypes.c_int
    for name in ("kt_setup", "kt_tick"):
        getattr(lib, name).argtypes = [ctypes.c_uint32]
        getattr(lib, name).restype = ctypes.c_int64
    u32 = ctypes.c_uint32
    lib.kt_message_rx.argtypes = [ctypes.c_char_p, ctypes.c_uint8, ctypes.c_int16, u32]
    lib.kt_message_rx.restype = ctypes.c_int
    lib.kt_message_tx.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_int), u32]
    lib.kt_message_tx.restype = ctypes.c_int
    lib.kt_message_tx_success.argtypes = [u32]
    lib.kt_message_tx_success.restype = ctypes.c_int
    lib.kt_tx_period.restype = ctypes.c_uint16
    lib.kt_set_light.argtypes = [ctypes.c_int16]
    lib.kt_set_light.restype = None
    lib.kt_log_take.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(ctypes.c_ulong)]
    lib.kt_log_take.restype = ctypes.c_size_t
    lib.kt_log_take_over_rate.restype = ctypes.c_ulong
    lib.kt_log_take_over_rate.argtypes = []
    lib.kt_state_size.restype = ctypes.c_size_t
    lib.kt_state_save.argtypes = [ctypes.c_char_p]
    lib.kt_state_load.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    free = ctypes.cast(lib.kt_free, ctypes.c_void_p).value
    # when no module uses the copy any more
    weakref.finalize(lib, _unload, lib._handle, free, folder if keep else None)
    return lib


def _unload(handle: int, free_address: int, folder: str | None = None) -> None:
    """Unmap a dropped copy's stack and unload it (its file is gone already, or in
    ``folder`` under --check-memory, removed now)."""
    import _ctypes

    ctypes.CFUNCTYPE(None)(free_address)()
    _ctypes.dlclose(handle)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


class TypedMessage(bytes):
    """A C program's 9 data bytes as they travel, with the message's ``type`` beside them
    (kilolib sends data, type and crc; the twin's channel carries the bytes object as it is,
    so the receiver's program sees the sender's type)."""

    type: int

    def __new__(cls, data: bytes, type: int = MESSAGE_NORMAL) -> TypedMessage:
        new = super().__new__(cls, data)
        new.type = type
        return new

    def __reduce__(self):
        return (TypedMessage, (bytes(self), self.type))


# kilolib's default kilo_tx_period (timer counts) and timer 0's counts per tick (kilolib.c)
KILOLIB_TX_PERIOD = 3906
TIMER_COUNTS_PER_TICK = 255


def tx_period_ticks(kilo_tx_period: int) -> int:
    """Ticks from one message on air to the next offer for a kilo_tx_period: kilolib's
    timer adds 255 counts a tick and offers once the count is past the period
    (kilolib.c TIMER0_COMPA_vect: ``tx_clock > kilo_tx_period``); 3906 gives 16."""
    return kilo_tx_period // TIMER_COUNTS_PER_TICK + 1


# The loaded copies by token, so that a pickled module state finds its copy again
# (restoring a state is possible only in the process, and while the copy, that saved it).
_COPIES: weakref.WeakValueDictionary[str, ctypes.CDLL] = weakref.WeakValueDictionary()


def encode_ark(message: Mapping[str, Any], uid: int) -> list[bytes]:
    """The 9-byte ARK messages (type ARK) for one overhead message, one per key.

    data[0..1] addressee uid (little-endian; 0xFFFF: every module), data[2] kind,
    data[3] value, data[4..8] zero.
    """
    out = []
    for key, value in message.items():
        if key not in ARK_KINDS:
            raise ValueError(
                f"ARK message key {key!r} has no layout for C programs (known: "
                f"{', '.join(ARK_KINDS)}; docs/kilolib.md)"
            )
        kind, values = ARK_KINDS[key]
        if value not in values:
            raise ValueError(f"ARK message {key}: value {value!r} not one of {list(values)}")
        to = uid if key in _ADDRESSED else ARK_BROADCAST_UID
        out.append(bytes([to & 0xFF, to >> 8, kind, values[value], 0, 0, 0, 0, 0]))
    return out


@register("program", ControllerInfo(param_names=("program", "cflags", "stack_kib", "cpu_budget_s")))
class KilobotProgram(Controller):
    """One module's copy of a compiled Kilobot C program (``program``: its .c file, a
    folder of .c files, or a list of .c files of one folder).

    ``cflags`` are added to the compiler's command line (e.g. ``["-DSPEED=2"]``);
    ``stack_kib`` is the program's own stack; ``cpu_budget_s`` the CPU time one call
    into the program may take (a loop that never waits is stopped there). A crash or
    an overrun raises :class:`ProgramCrashed`. The log (``printf``) is kept in
    ``program_log``; ``bad_crc_messages`` counts messages not sent for a wrong crc.
    """

    led_legend = ((None, "LED as set by the program (kilolib RGB)"),)

    def __init__(
        self,
        program: str | Sequence[str] | None = None,
        cflags: Sequence[str] = (),
        stack_kib: int = 256,
        cpu_budget_s: float = 2.0,
    ):
        given = {
            "program": program,
            "cflags": list(cflags) if not isinstance(cflags, str) else cflags,
        }
        given |= {"stack_kib": stack_kib, "cpu_budget_s": cpu_budget_s}
        checks.raise_if(program_params_problems(given), "controller 'program'")
        self.cpu_budget_s = float(cpu_budget_s)
        self.program = program_label(program)
        if not isinstance(program, str):
            program = [str(f) for f in program]
        self._lib = load_private_copy(build_program(program, tuple(cflags)))
        self._token = uuid.uuid4().hex
        _COPIES[self._token] = self._lib
        self._image: bytes | None = None  # a saved state to put back before the next call
        self._guard = _guard_lib()
        self._out = _Out.in_dll(self._lib, "kt_out")
        self._tick = self._lib.kt_tick
        self._stack_bytes = stack_kib * 1024
        self._wake = 0  # the first tick at which the program may run
        self._tx_buf = ctypes.create_string_buffer(10)
        self._tx_changes = ctypes.c_int(0)
        self._log: list[bytes] = []  # decoded once, whole (a character may span printfs)
        self._over_rate = 0  # printf calls dropped for the cap
        self._over_rate_noted = False
        self._uid = 0
        self._light = 0  # get_ambientlight() as last handed to the program
        self.finished = False  # main() returned
        self.bad_crc_messages = 0

    # --- the controller protocol -----------------------------------------------------
    def setup(self, fw: Firmware) -> None:
        if self._image is not None:
            self._restore()
        seed = int(fw.rng.integers(0, 2**63))  # rand_hard's stream, from the module's own
        period_us = round(1e6 / fw.ticks_per_s)
        guard_ptr = self._guard.kt_guard_thread()  # this thread's guard (set up once)
        if not guard_ptr:
            raise RuntimeError("program: could not set up the crash guard (kt_guard.c)")
        guard = guard_ptr.contents
        guard.budget_us = round(self.cpu_budget_s * 1e6)
        self._uid = fw.uid
        rc = self._lib.kt_init(
            fw.uid,
            fw.kilo_straight_left,
            fw.kilo_straight_right,
            fw.kilo_turn_left,
            fw.kilo_turn_right,
            period_us,
            seed,
            self._stack_bytes,
            ctypes.addressof(guard),
        )
        if rc != 0:
            raise RuntimeError(f"program {self.program}: kt_init failed ({rc}) in module {fw.uid}")
        light = getattr(fw, "ambient_light", None)
        if light is not None:  # setup() may read the light sensor too
            self._lib.kt_set_light(light)
            self._light = light
        self._report(fw, self._lib.kt_setup(fw.kilo_ticks))

    def loop(self, fw: Firmware) -> None:
        light = getattr(fw, "ambient_light", None)  # the scenario's lamps, when it has some
        if light is not None and light != self._light:
            if self._image is not None:
                self._restore()
            self._lib.kt_set_light(light)
            self._light = light
        ticks = fw.kilo_ticks
        if ticks >= self._wake:
            if self._image is not None:
                self._restore()
            self._report(fw, self._tick(ticks))

    def message_tx(self, fw: Firmware) -> bytes | None:
        if self._image is not None:
            self._restore()
        rc = self._lib.kt_message_tx(self._tx_buf, ctypes.byref(self._tx_changes), fw.kilo_ticks)
        if self._tx_changes.value:
            self._apply(fw, self._tx_changes.value)
        if rc == 1:
            raw = self._tx_buf.raw
            return TypedMessage(raw[:9], raw[9])
        if rc == -1:
            self.bad_crc_messages += 1
        return None

    def message_rx(self, fw: Firmware, data: bytes, distance_mm: int) -> None:
        if self._image is not None:
            self._restore()
        kind = getattr(data, "type", MESSAGE_NORMAL)  # a Python controller's: NORMAL
        changes = self._lib.kt_message_rx(bytes(data), kind, int(distance_mm), fw.kilo_ticks)
        if changes:
            self._apply(fw, changes)

    def message_tx_success(self, fw: Firmware) -> None:
        if self._image is not None:
            self._restore()
        changes = self._lib.kt_message_tx_success(fw.kilo_ticks)
        if changes:
            self._apply(fw, changes)

    def ark_rx(self, fw: Firmware, message: Mapping[str, Any]) -> None:
        if self._image is not None:
            self._restore()
        for data in encode_ark(message, fw.uid):
            changes = self._lib.kt_message_rx(data, MESSAGE_ARK, 0, fw.kilo_ticks)
            if changes:
                self._apply(fw, changes)

    def tx_period_ticks(self) -> int | None:
        """The program's transmit period in ticks when it wrote kilo_tx_period (read at
        each send, twin/firmware.py); None: the firmware's own (tx_period_ticks)."""
        if self._image is not None:
            self._restore()
        period = self._lib.kt_tx_period()
        return None if period == KILOLIB_TX_PERIOD else tx_period_ticks(period)

    # --- what the program set ----------------------------------------------------------
    def _report(self, fw: Firmware, report: int) -> None:
        self._wake = report >> 8
        if report & 0xFF:
            self._apply(fw, report & 0xFF)

    def _apply(self, fw: Firmware, changes: int) -> None:
        out = self._out
        if changes & _MOTORS:
            fw.set_motors(out.left, out.right)
        if changes & _SPINUP:
            fw.spinup_motors()
        if changes & _COLOR:
            c = out.color
            fw.set_color((c & 3, (c >> 2) & 3, (c >> 4) & 3))
        if changes & _LOG:
            self._take_log()
        if changes & _FINISHED:
            self.finished = True
        if changes & _CRASHED:
            self.raise_crash()

    def _take_log(self) -> None:
        buf = ctypes.create_string_buffer(16384)
        dropped = ctypes.c_ulong(0)
        n = self._lib.kt_log_take(buf, len(buf), ctypes.byref(dropped))
        self._log.append(buf.raw[:n])
        if dropped.value:
            self._log.append(DROP_NOTE.format(dropped.value).encode())
        over = self._lib.kt_log_take_over_rate()
        if over:
            self._over_rate += over
            if not self._over_rate_noted:  # once per module: a flood writes one line
                self._over_rate_noted = True
                self._log.append(OVER_RATE_NOTE.encode())

    @property
    def program_log(self) -> str:
        """Everything the program printed so far (under the cap, LOG_BYTES_PER_S)."""
        text = b"".join(self._log).decode("utf-8", errors="replace")
        if self._over_rate:
            return text + f"[kilotwin: {self._over_rate} printf calls dropped]\n"
        return text

    # --- the compiled runtime (twin/c/runtime.c runs this module's calls) ----------------
    def compiled_program(self) -> dict[str, int]:
        """The addresses of this copy's kt_* calls and its kt_out, for twin/c/runtime.c
        (its saved state put back first: the runtime calls in from now on)."""
        if self._image is not None:
            self._restore()
        lib = self._lib
        names = ("tick", "message_rx", "message_tx", "message_tx_success", "tx_period")
        calls = {name: "kt_" + name for name in names}
        calls |= {"log_take": "kt_log_take", "log_over_rate": "kt_log_take_over_rate"}
        calls["set_light"] = "kt_set_light"
        out = {key: ctypes.cast(getattr(lib, c), ctypes.c_void_p).value for key, c in calls.items()}
        out["out"] = ctypes.addressof(self._out)
        return out

    def compiled_took(
        self,
        wake: int,
        log: bytes,
        finished: bool,
        bad_crc: int,
        over_rate: int,
        noted: bool,
        light: int,
    ) -> None:
        """What the compiled runtime ran of this module since it last reported (its wake,
        its log as _take_log writes it, main's return, the counts, the light it handed
        over last): now this module's."""
        self._wake = wake
        self._light = light
        if log:
            self._log.append(log)
        self.finished = self.finished or finished
        self.bad_crc_messages += bad_crc
        self._over_rate += over_rate
        self._over_rate_noted = noted

    def raise_crash(self) -> None:
        """Raise the :class:`ProgramCrashed` of this module's crash (a call's change mask
        said so, or the compiled runtime stopped at it)."""
        raise ProgramCrashed(
            self._uid, self.program, self._lib.kt_crash_signal(), self.cpu_budget_s, _asan_report()
        )

    # --- state: Trial.get_state / set_state, and pickling within this process -------------
    def _save(self) -> bytes:
        """The copy's globals and the program's stack now (kilolib_twin.c kt_state_save)."""
        buf = ctypes.create_string_buffer(self._lib.kt_state_size())
        self._lib.kt_state_save(buf)
        return buf.raw

    def _restore(self) -> None:
        image, self._image = self._image, None
        self._lib.kt_state_load(image, len(image))

    def __deepcopy__(self, memo: dict) -> KilobotProgram:
        """A module whose program resumes from now: the memory is put back at its next call.

        Shares the loaded copy (the same addresses, which the saved stack points into), so
        of an original and its copies only one may go on running: the runtime's
        ``set_state`` replaces every controller at once, as it must.
        """
        new = object.__new__(type(self))
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            shared = key in _SHARED
            new.__dict__[key] = value if shared else copy.deepcopy(value, memo)
        new._image = self._image if self._image is not None else self._save()
        return new

    def __reduce__(self):
        state = {k: v for k, v in self.__dict__.items() if k not in _SHARED}
        state["_image"] = self._image if self._image is not None else self._save()
        return (_unpickle_program, (state,))


_SHARED = frozenset({"_lib", "_out", "_tick", "_guard", "_tx_buf", "_tx_changes"})


def _unpickle_program(state: dict) -> KilobotProgram:
    """A pickled module back onto its loaded copy (same process, copy still loaded)."""
    lib = _COPIES.get(state["_token"])
    if lib is None:
        raise ValueError(
            f"program {state['program']}: this module state was saved by another process or "
            "from a trial that is gone; a C program's state restores only into the trial that "
            "saved it (docs/kilolib.md)"
        )
    new = object.__new__(KilobotProgram)
    new.__dict__.update(state)
    new._lib = lib
    new._out = _Out.in_dll(lib, "kt_out")
    new._tick = lib.kt_tick
    new._guard = _guard_lib()
    new._tx_buf = ctypes.create_string_buffer(10)
    new._tx_changes = ctypes.c_int(0)
    return new
