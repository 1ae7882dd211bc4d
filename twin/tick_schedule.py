"""When each module's firmware ticks: its random phase, its own clock rate, and the
ticks of each channel window in time order."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kilotwin.twin.module_firmware import FirmwareParams, ModuleFirmware
from kilotwin.twin.runtime_state import RuntimeState


@dataclass(frozen=True)
class TickSchedule:
    """Module m's k-th tick is at ``phase_s[m] + k * period_s[m]``; windows (slots) last
    ``slot_period_s``. With equal clocks ``order`` lists the modules by phase, as each
    ticks once per window in that order."""

    tick_phase_s: np.ndarray  # (n,) first tick, in [0, slot_period_s)
    tick_period_s: np.ndarray  # (n,) each module's own tick period
    slot_period_s: float
    phase_s: list[float]  # the same as Python floats (the hot loop reads them)
    period_s: list[float]
    order: list[int] | None  # equal clocks: modules by (phase, index); None otherwise
    order_phase_s: np.ndarray | None  # their phases in that order

    @classmethod
    def draw(cls, n: int, params: FirmwareParams, rng: np.random.Generator) -> TickSchedule:
        """Phases uniform over one period, then clock rates (spread ``clock_rate_std``)."""
        period = params.tick_period_s
        tick_phase_s = rng.uniform(0.0, period * (1.0 - 1e-9), n)
        rate = 1.0 + params.clock_rate_std * rng.standard_normal(n)
        tick_period_s = period / rate
        phase_s = [float(x) for x in tick_phase_s]
        order = (
            sorted(range(n), key=lambda m: (phase_s[m], m))
            if params.clock_rate_std == 0.0
            else None
        )
        return cls(
            tick_phase_s=tick_phase_s,
            tick_period_s=tick_period_s,
            slot_period_s=period,
            phase_s=phase_s,
            period_s=[float(x) for x in tick_period_s],
            order=order,
            order_phase_s=None if order is None else np.array([phase_s[m] for m in order]),
        )

    def tick_time_s(self, m: int, tick: int) -> float:
        """Time of module m's tick number ``tick``."""
        return self.phase_s[m] + tick * self.period_s[m]

    def next_slot(self, state: RuntimeState, fws: Sequence[ModuleFirmware]) -> None:
        """Start ``state``'s next window: list its ticks in time order."""
        state.slot += 1
        end = (state.slot + 1) * self.slot_period_s
        state.slot_end_s = end
        state.cursor = 0
        if self.order is not None:  # equal clocks: every module ticks once per slot
            # phase + k * period, as the general path computes it (one rounding each)
            state.slot_times = (self.order_phase_s + state.slot * self.period_s[0]).tolist()
            state.slot_modules = self.order
            return
        ticks = []
        for m, fw in enumerate(fws):
            k = fw.kilo_ticks
            t = self.phase_s[m] + k * self.period_s[m]
            while t < end:
                ticks.append((t, m))
                k += 1
                t = self.phase_s[m] + k * self.period_s[m]
        ticks.sort()
        state.slot_times = [t for t, _ in ticks]
        state.slot_modules = [m for _, m in ticks]
