"""What the C-program tests share: a calibration, a program written from a body, a runtime
of programs on a grid, stepping it, and reading numbers from the modules' logs."""

import textwrap

import numpy as np

from kilotwin.controllers.c_program import KilobotProgram
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import MotorCalibration

CAL = MotorCalibration(straight_left=80, straight_right=75, turn_left=90, turn_right=85)
T_US = 32800  # one tick of the twin's kilolib clock
MAIN = """
int main(void) {
    kilo_init();
    kilo_message_rx = rx;
    kilo_message_tx = tx;
    kilo_message_tx_success = tx_ok;
    kilo_start(setup, loop);
    return 0;
}
"""  # a program's main with the three callbacks rx, tx and tx_ok


def program(tmp_path, body: str, name: str = "prog.c"):
    """A program file: kilolib.h and debug.h, then ``body`` (dedented)."""
    path = tmp_path / name
    path.write_text("#include <kilolib.h>\n#include <debug.h>\n" + textwrap.dedent(body))
    return path


def runtime(path, rows, cols, seed=0, spacing=0.06, cls=KilobotProgram, **kw):
    """A runtime of ``cls(path)`` modules on a rows x cols grid of ``spacing`` metres."""
    n = rows * cols
    ctrls = [cls(str(path)) for _ in range(n)]
    rt = FirmwareRuntime(ctrls, [CAL] * n, rows=rows, cols=cols, seed=seed, **kw)
    ij = np.indices((rows, cols)).reshape(2, -1).T
    return rt, ctrls, spacing * ij.astype(float)


def run(rt, t_end, pos, dt=0.01):
    """Advance ``rt`` to ``t_end`` in steps of ``dt`` with the modules at ``pos``."""
    for k in range(1, int(round(t_end / dt)) + 1):
        rt.advance(k * dt, pos)


def log_ints(ctrl):
    """Each line of a module's program log as a list of ints."""
    return [[int(x) for x in line.split()] for line in ctrl.program_log.splitlines()]
