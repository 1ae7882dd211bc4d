"""Which modules' motor duties changed since the physics last read them.

The physics copies only those rows (most co-simulation steps: none), so a 49-module
lattice is not rewritten every 10 ms.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

from kilotwin.twin.module_firmware import ModuleFirmware
from kilotwin.twin.runtime_state import RuntimeState


def note_motors(state: RuntimeState, m: int, fw: ModuleFirmware, t_s: float) -> None:
    """After module m's tick at ``t_s``: remember a motor change and a spin-up's end."""
    if fw._motors_changed:
        fw._motors_changed = False
        state.duty_dirty.append(m)
        if fw._spin_end_s > t_s:
            heapq.heappush(state.spin_ends, (fw._spin_end_s, m))


def duty_updates(
    state: RuntimeState, fws: Sequence[ModuleFirmware], t_s: float
) -> list[tuple[int, int, int]]:
    """``(index, left, right)`` of each module whose duties at ``t_s`` differ from the last
    ones reported (every module the first time, and after ``state.duty_reported = None``)."""
    ends = state.spin_ends
    if not state.duty_dirty and not (ends and ends[0][0] <= t_s) and state.duty_reported:
        return []  # nothing changed: most steps
    candidates, state.duty_dirty = state.duty_dirty, []
    while ends and ends[0][0] <= t_s:
        candidates.append(heapq.heappop(ends)[1])
    reported = state.duty_reported
    if reported is None:
        reported = state.duty_reported = [None] * len(fws)
        candidates = range(len(fws))
    out = []
    for m in candidates:
        duty = fws[m].duties_at(t_s)
        if duty != reported[m]:
            reported[m] = duty
            out.append((m, duty[0], duty[1]))
    return out
