"""The kilolib API of one module: its calibrated duties, its timing, its firmware.

:class:`ModuleFirmware` is what a controller sees as ``fw`` (controllers.base.Firmware):
the tick counter, the motors with kilolib's spin-up, the LED, the module's own random
generator. The firmware runtime (twin/firmware.py) owns one per module and ticks it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from kilotwin.models import checks
from kilotwin.models.actuation import SPINUP_DUTY, SPINUP_S
from kilotwin.models.kilobot import TICK_PERIOD_S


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
