"""Module faults: a wrapper that turns a module's motors and/or its IR off from a given time.

The wrapped controller keeps running (its program does not know it has failed):
with ``motors_off`` its motor commands reach nothing (duties 0, no spin-up); with
``ir_off`` it neither transmits nor receives. twin/run.py wraps the modules named
in ``Scenario.faults``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from kilotwin.controllers.base import (
    Abilities,
    Controller,
    Firmware,
    abilities,
    effective_params,
    report,
)

_TICK_ROUNDING = 1e-9  # ticks: a product this close above a whole tick is that tick


class _DeadMotors:
    """The firmware as a module with failed motors sees it: motor commands do nothing."""

    def __init__(self, fw: Firmware):
        self._fw = fw

    def __getattr__(self, name: str) -> Any:
        if name == "_fw":  # not yet set (copy/deepcopy): no recursion
            raise AttributeError(name)
        return getattr(self._fw, name)

    def set_motors(self, left: int, right: int) -> None:
        self._fw.set_motors(0, 0)

    def spinup_motors(self) -> None:
        pass


class FailedModule(Controller):
    """Runs ``inner`` but with motors and/or IR dead from ``after_s`` (module clock) on."""

    def __init__(
        self, inner: Controller, motors_off: bool = True, ir_off: bool = False, after_s: float = 0.0
    ):
        if after_s < 0:
            raise ValueError(f"after_s: must be >= 0, got {after_s}")
        self.inner = inner
        self.motors_off = motors_off
        self.ir_off = ir_off
        self.after_s = after_s
        self._stopped = False
        self._dead: _DeadMotors | None = None  # the firmware as the inner controller sees it

    def fault_tick(self, fw: Firmware) -> int:
        """The module's first tick with the fault (by its own tick count): the first at or
        after ``after_s``, a tick that falls on it to a rounding included (61 x 32.8 ms is
        tick 61, though 61 * 0.0328 * (1 / 0.0328) is a hair above 61)."""
        return math.ceil(self.after_s * fw.ticks_per_s - _TICK_ROUNDING)

    def failed(self, fw: Firmware) -> bool:
        """Whether the fault has started."""
        return fw.kilo_ticks >= self.fault_tick(fw)

    def _fw(self, fw: Firmware) -> Firmware:
        if self.motors_off and self.failed(fw):
            if not self._stopped:
                fw.set_motors(0, 0)
                self.mark_stopped(fw)
            return self._dead  # type: ignore[return-value]
        return fw

    @property
    def stopped(self) -> bool:
        """Whether the fault has stopped the motors (its one ``set_motors(0, 0)`` made)."""
        return self._stopped

    def mark_stopped(self, fw: Firmware) -> None:
        """Record the stop as made (the compiled runtime, twin/c/runtime.c, made it)."""
        self._stopped = True
        if self._dead is None:
            self._dead = _DeadMotors(fw)

    def abilities(self) -> Abilities:
        """The inner controller's (on a schedule where it is: the fault's start is then one
        more wake; one that wakes every tick needs none), never batched or compiled (those
        are a class's, not a wrapper's). A wrapper that declared a schedule for an inner
        controller without one made the runtime hand that one messages between ticks,
        where a C program that lights its LED on a message stopped the trial."""
        inner = abilities(self.inner)
        return dataclasses.replace(inner, rx_batch=None, compiled_interface=None)

    def next_wake_tick(self, fw: Firmware) -> int:
        """The inner controller's wake (now, if it declares none), or the fault's start."""
        declares = abilities(self.inner).wakes_on_schedule
        wake = self.inner.next_wake_tick(fw) if declares else fw.kilo_ticks
        if self.motors_off and not self._stopped:
            wake = min(wake, self.fault_tick(fw))
        return wake

    def setup(self, fw: Firmware) -> None:
        self.inner.setup(self._fw(fw))

    def loop(self, fw: Firmware) -> None:
        self.inner.loop(self._fw(fw))

    def message_tx(self, fw: Firmware) -> bytes | None:
        if self.ir_off and self.failed(fw):
            return None
        return self.inner.message_tx(self._fw(fw))

    def message_rx(self, fw: Firmware, data: bytes, distance_mm: int) -> None:
        """The inner controller's, with dead motors from the fault on; never the stop
        itself: the runtime may call it between ticks, where no motor may change (the
        fault tick's loop stops them)."""
        if self.ir_off and self.failed(fw):
            return
        failed = self.motors_off and self.failed(fw)
        dead = self._dead if self._dead is not None else _DeadMotors(fw)  # one per module
        self.inner.message_rx(dead if failed else fw, data, distance_mm)

    def ark_rx(self, fw: Firmware, message: Mapping[str, Any]) -> None:
        self.inner.ark_rx(self._fw(fw), message)

    def listens_to(self, fw: Firmware) -> Any:
        """The inner controller's (None: every sender)."""
        return self.inner.listens_to(fw) if abilities(self.inner).listens_selectively else None

    def message_tx_success(self, fw: Firmware) -> None:
        """The inner controller's, if it has one, with dead motors from the fault on (it
        runs at a tick, as loop does: the stop may be made there)."""
        if abilities(self.inner).tx_success:
            self.inner.message_tx_success(self._fw(fw))

    def tx_period_ticks(self) -> int | None:
        """The inner controller's own transmit period, if it has one."""
        return self.inner.tx_period_ticks() if abilities(self.inner).tx_period else None

    def effective_params(self) -> dict[str, Any] | None:
        """The inner controller's."""
        return effective_params(self.inner)

    @property
    def slot_counts(self) -> Any:  # type: ignore[override]
        return report(self.inner, "slot_counts")

    @property
    def program_log(self) -> str:  # type: ignore[override]
        return report(self.inner, "program_log")

    @property
    def solve_times_s(self) -> Any:  # type: ignore[override]
        return report(self.inner, "solve_times_s")

    def __getattr__(self, name: str) -> Any:
        # "inner" not yet set (copy/deepcopy): no recursion; a special name (__deepcopy__,
        # __reduce_ex__, ...) is never the inner controller's, or a copy would be it alone
        if name == "inner" or (name.startswith("__") and name.endswith("__")):
            raise AttributeError(name)
        return getattr(self.inner, name)
