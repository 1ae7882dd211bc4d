"""Simulated seconds per wall second of the firmware runtime and IR channel, 49 modules.

Runs a 7 x 7 lattice at 7 cm spacing for 60 simulated seconds with a 5 ms
co-simulation step (the planar level's), once with a trivial controller and
once with every module broadcasting at kilolib's rate and decoding what it hears.
"""

from __future__ import annotations

import time

import numpy as np

from kilotwin.controllers.base import Firmware
from kilotwin.controllers.open_loop import OpenLoop
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import MotorCalibration


class Chatty(OpenLoop):
    """Broadcasts its uid, keeps the nearest neighbour heard, turns towards it."""

    def setup(self, fw: Firmware) -> None:
        self.nearest_mm = 255
        self.msg = bytes([fw.uid, 0, 0, 0, 0, 0, 0, 0, 0])

    def loop(self, fw: Firmware) -> None:
        if fw.kilo_ticks % 32 == 0:
            if self.nearest_mm < 80:
                fw.set_motors(fw.kilo_turn_left, 0)
            else:
                fw.set_motors(fw.kilo_straight_left, fw.kilo_straight_right)
            self.nearest_mm = 255

    def message_tx(self, fw: Firmware) -> bytes | None:
        return self.msg

    def message_rx(self, fw: Firmware, data: bytes, distance_mm: int) -> None:
        self.nearest_mm = min(self.nearest_mm, distance_mm)


def bench(factory: type, sim_s: float = 60.0, step_s: float = 0.005) -> tuple[float, float, str]:
    """(simulated s per CPU s, simulated s per wall s, channel counters) for 49 modules."""
    rows = cols = 7
    n = rows * cols
    cal = [MotorCalibration(80, 80, 90, 90)] * n
    rt = FirmwareRuntime([factory() for _ in range(n)], cal, rows=rows, cols=cols, seed=1)
    ij = np.indices((rows, cols)).reshape(2, -1).T
    pos = 0.07 * ij.astype(float)
    steps = int(round(sim_s / step_s))
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(1, steps + 1):
        t = k * step_s
        rt.advance(t, pos)
        rt.duties(t)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sim_s / cpu, sim_s / wall, str(rt.channel.stats)


def main() -> None:
    for name, factory in (("trivial controller", OpenLoop), ("message traffic", Chatty)):
        per_cpu, per_wall, stats = bench(factory)
        print(
            f"{name:20s}: {per_cpu:6.1f} simulated s per CPU s, {per_wall:6.1f} per wall s\n"
            f"{'':22s}{stats}"
        )


if __name__ == "__main__":
    main()
