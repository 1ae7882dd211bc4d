"""Kilobot C programs on the compiled runtime (twin/c/runtime.c calls each module's copy):
equal to the Python runtime to the bit, in lattices and free swarms, with ARK, faults,
typed messages, transmit successes, their own transmit periods, LEDs, logs, crashes,
restores, unequal clocks and programs beside rule-c; and the cases it leaves to Python."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest

from kilotwin.controllers.c_build import find_compiler
from kilotwin.controllers.c_program import KilobotProgram, ProgramCrashed
from kilotwin.twin import compiled_runtime
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import FirmwareParams
from kilotwin.twin.scenario import (
    FaultConfig,
    LatticeConfig,
    ProgramConfig,
    SuccessConfig,
    builtin,
)
from kilotwin.twin.trial import Trial

from ..controllers.kilolib_harness import CAL, MAIN, program
from .test_compiled_runtime import _assert_same as assert_same_trial
from .test_compiled_runtime import _outcome as trial_outcome

pytestmark = pytest.mark.skipif(
    find_compiler() is None or compiled_runtime._library() is None,
    reason="needs a C compiler (cc) and numpy's libnpyrandom.a",
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "kilobot"

# Every kilolib call the compiled runtime makes in Python's place: typed messages (type 3
# from odd uids), a transmit success that counts, prints and sets the motors, its own kilo_tx_period
# (changed at the 8th success), a bad crc every 7th offer, motors and LED set on a
# message, spin-ups, ARK messages printed, and a printf flood past the cap at 3 s.
EVERYTHING = (
    """
static message_t out;
static uint32_t sent, offers, heard, arks;
static void rx(message_t *m, distance_measurement_t *d) {
    if (m->type == ARK) {
        arks++;
        printf("ark %u %u %u %u\\n", m->data[0], m->data[2], m->data[3], kilo_ticks);
        return;
    }
    heard++;
    set_color(RGB(m->data[0] & 3, m->type & 3, heard & 3));
    if ((heard & 15) == 0) set_motors(kilo_turn_left, 0);
    if ((heard & 31) == 0) printf("rx %u %u %u\\n", m->data[0], estimate_distance(d), m->type);
}
static message_t *tx(void) {
    offers++;
    out.type = (kilo_uid & 1) ? 3 : NORMAL;
    out.data[0] = kilo_uid & 0xFF;
    out.data[1] = offers & 0xFF;
    out.crc = message_crc(&out);
    if (offers % 7 == 0) out.crc ^= 1;
    return &out;
}
static void tx_ok(void) {
    sent++;
    if ((sent & 1) == 0) set_motors(kilo_turn_left, kilo_turn_right);
    if (sent == 8) kilo_tx_period = 1200 + 300 * (kilo_uid % 4);
    if ((sent & 3) == 0) printf("sent %u at %u\\n", sent, kilo_ticks);
}
void setup(void) { spinup_motors(); set_motors(kilo_straight_left, kilo_straight_right); }
void loop(void) {
    if (kilo_ticks % 45 == 0) { spinup_motors(); set_motors(kilo_straight_left, 0); }
    if (kilo_ticks % 45 == 20) set_motors(kilo_straight_left, kilo_straight_right);
    if (kilo_ticks > 91 && kilo_ticks < 96)
        for (int i = 0; i < 40; ++i)
            printf("flood %u %d ..................................\\n", kilo_ticks, i);
    delay(30);
}
"""
    + MAIN
)


def _program(path) -> dict:
    return {"controller": "program", "controller_params": {"program": str(path)}}


def _outcome(trial: Trial) -> dict:
    """What test_compiled_runtime compares, and each program's LED, log and bad crcs."""
    ctrls = [trial.runtime.controller(m) for m in range(trial.layout.n_modules)]
    return trial_outcome(trial) | {
        "colors": trial.runtime.colors(),
        "logs": [c.program_log for c in ctrls],
        "bad_crc": [getattr(c, "bad_crc_messages", None) for c in ctrls],
    }


def _assert_same(a: dict, b: dict) -> None:
    assert_same_trial(a, b)
    assert np.array_equal(a["colors"], b["colors"])
    assert a["logs"] == b["logs"] and a["bad_crc"] == b["bad_crc"]


def _both(scenario, until_s: float | None = None) -> tuple[Trial, Trial]:
    """The scenario on the compiled runtime (checked to have run there) and in Python."""
    until_s = scenario.duration_s if until_s is None else until_s
    trials = []
    for compiled in (True, False):
        trial = Trial(scenario, compiled_runtime=compiled)
        trial.advance(until_s)
        assert trial.runtime.compiled == compiled
        trials.append(trial)
    return trials[0], trials[1]


def _two_runtimes(path, rows, cols, seed, steps, before_step=None, **kw):
    """A compiled and a Python FirmwareRuntime of ``path`` on a grid at 6 cm, each
    advanced ``steps`` steps of 10 ms (``before_step(rt, k)`` before step k)."""
    n = rows * cols
    pos = 0.06 * np.indices((rows, cols)).reshape(2, -1).T.astype(float)
    runtimes = []
    for compiled in (True, False):
        ctrls = [KilobotProgram(str(path)) for _ in range(n)]
        rt = FirmwareRuntime(
            ctrls, [CAL] * n, rows=rows, cols=cols, seed=seed, compiled=compiled, **kw
        )
        for k in range(1, steps + 1):
            if before_step is not None:
                before_step(rt, k)
            rt.advance(k * 0.01, pos)
        assert rt.compiled == compiled
        runtimes.append(rt)
    return runtimes


def _lattice(rows: int, seconds: float, seed: int = 0, protocol: str = "straight", **changes):
    sc = builtin(protocol, rows, rows)
    return sc.replace(duration_s=seconds, seed=seed, success=SuccessConfig(kind="none"), **changes)


@pytest.mark.parametrize(
    "example, rows, seconds",
    [
        ("sync_flash.c", 3, 12.0),  # LEDs every period, messages, a log
        ("gradient_follow.c", 3, 12.0),  # messages steer the motors, a log
        ("disperse.c", 3, 8.0),
        ("blink_forward.c", 2, 6.0),
        ("orbit.c", 2, 6.0),
    ],
)
def test_examples_equal_to_the_python_runtime(example, rows, seconds):
    compiled, python = _both(_lattice(rows, seconds, **_program(EXAMPLES / example)))
    _assert_same(_outcome(compiled), _outcome(python))
    assert compiled._window is not None  # the whole step ran in C too


def test_every_kilolib_call_equal_to_the_python_runtime(tmp_path):
    path = program(tmp_path, EVERYTHING)
    compiled, python = _both(_lattice(3, 10.0, seed=4, **_program(path)))
    a, b = _outcome(compiled), _outcome(python)
    _assert_same(a, b)
    logs = "".join(a["logs"])
    assert "sent 24" in logs and "rx " in logs  # successes and messages went round
    assert "printf over 4096 bytes per second" in logs  # the cap's note, in its place
    assert min(a["bad_crc"]) > 0 and a["channel"]["delivered"] > 500
    assert len(np.unique(a["recorded"]["led_rgb"].reshape(-1, 3), axis=0)) > 4


def test_ark_messages_reach_programs_as_in_python(tmp_path):
    # deform: the ARK's deform message to every module; circle: the target bits each sample
    path = program(tmp_path, EVERYTHING)
    for protocol, seconds in (("deform", 42.0), ("circle", 6.0)):
        scenario = _lattice(2, seconds, seed=1, protocol=protocol, **_program(path))
        compiled, python = _both(scenario)
        a = _outcome(compiled)
        _assert_same(a, _outcome(python))
        assert "ark " in "".join(a["logs"]), protocol


@pytest.mark.parametrize(
    "fault",
    [
        FaultConfig(module=5, after_s=3.0),  # motors off
        FaultConfig(module=2, motors_off=False, ir_off=True, after_s=2.5),
        FaultConfig(module=7, ir_off=True, after_s=0.0),
    ],
)
def test_faults_around_programs_equal_to_the_python_runtime(tmp_path, fault):
    path = program(tmp_path, EVERYTHING)
    scenario = _lattice(3, 8.0, seed=2, faults=(fault,), **_program(path))
    compiled, python = _both(scenario)
    a = _outcome(compiled)
    _assert_same(a, _outcome(python))
    if fault.motors_off:  # every call after the fault set the motors of a dead module
        assert a["duties"][fault.module - 1].tolist() == [0, 0]


def test_programs_beside_rule_c_and_unequal_clocks(tmp_path):
    path = program(tmp_path, EVERYTHING)
    mixed = _lattice(3, 8.0, seed=5, controller="rule-c").replace(
        programs=(ProgramConfig(file=str(path), modules=(1, 5, 9)),)
    )
    compiled, python = _both(mixed)
    _assert_same(_outcome(compiled), _outcome(python))
    assert "sent" in compiled.runtime.controller(4).program_log
    params = dataclasses.replace(FirmwareParams(), clock_rate_std=0.03)
    runtimes = _two_runtimes(path, 2, 3, seed=1, steps=400, params=params)
    for m in range(6):
        assert runtimes[0].controller(m).program_log == runtimes[1].controller(m).program_log
    assert np.array_equal(runtimes[0].colors(), runtimes[1].colors())
    assert np.array_equal(runtimes[0].kilo_ticks(), runtimes[1].kilo_ticks())
    assert np.array_equal(runtimes[0].duties(4.0), runtimes[1].duties(4.0))


def test_a_free_swarm_of_300_runs_compiled_as_in_python():
    side = 0.06 * 18 + 0.4
    swarm = _lattice(2, 1.5, seed=3, **_program(EXAMPLES / "disperse.c")).replace(
        lattice=LatticeConfig(15, 20, links="none"),
        arena=dataclasses.replace(builtin("straight", 2, 2).arena, size_m=side),
        start=dataclasses.replace(
            builtin("straight", 2, 2).start, com_xy_m=(side / 2, side / 2), spacing_m=0.06
        ),
    )
    compiled, python = _both(swarm)
    assert compiled.runtime.compiled_unsupported() is None  # more than 255, all programs
    a = _outcome(compiled)
    _assert_same(a, _outcome(python))
    assert a["channel"]["delivered"] > 1000


CRASH_AT = {  # the crash in each kind of call into the program (module 3, about 2.3 s)
    "loop": ("void loop(void) { if (kilo_uid == 3 && kilo_ticks == 70) die(); }", "SIGSEGV"),
    "rx": ("static void rx(message_t *m, distance_measurement_t *d) {\n"
           "    (void)m; (void)d; if (kilo_uid == 3 && kilo_ticks >= 70) abort(); }\n"
           "void loop(void) {}", "SIGABRT"),
    "tx_success": ("static void tx_ok(void) { if (kilo_uid == 3 && kilo_ticks >= 70) die(); }\n"
                   "void loop(void) {}", "SIGSEGV"),
}  # fmt: skip


@pytest.mark.parametrize("where", sorted(CRASH_AT))
def test_a_crash_raises_the_same_error_with_the_record_kept(tmp_path, where):
    body, signal = CRASH_AT[where]
    path = program(
        tmp_path,
        """
        #include <stdlib.h>
        static volatile int *nowhere;
        static message_t out;
        static void die(void) { printf("bye\\n"); *nowhere = 1; }
        static message_t *tx(void) { out.crc = message_crc(&out); return &out; }
        void setup(void) { set_motors(kilo_straight_left, kilo_straight_right); }
        """
        + body
        + """
        int main(void) {
            kilo_init();
            kilo_message_tx = tx;
        """
        + ("    kilo_message_rx = rx;\n" if where == "rx" else "")
        + ("    kilo_message_tx_success = tx_ok;\n" if where == "tx_success" else "")
        + "    kilo_start(setup, loop);\n    return 0;\n}\n",
    )
    scenario = _lattice(2, 5.0, **_program(path))
    seen = []
    for compiled in (True, False):
        trial = Trial(scenario, compiled_runtime=compiled)
        with pytest.raises(ProgramCrashed) as err:
            trial.advance(5.0)
        log = trial.runtime.controller(2).program_log
        seen.append((str(err.value), trial.recorder.arrays(), log, trial.runtime.kilo_ticks()))
    (msg_a, rec_a, log_a, ticks_a), (msg_b, rec_b, log_b, ticks_b) = seen
    assert msg_a == msg_b and "module 3" in msg_a and signal in msg_a
    assert np.array_equal(ticks_a, ticks_b)  # the crash's tick went no further
    assert log_a == log_b == ("" if where == "rx" else "bye\n")
    for key in rec_a:
        assert np.array_equal(rec_a[key], rec_b[key]), key
    assert 2.0 < rec_a["t_s"][-1] < 3.0  # kept up to tick 70 (2.3 s of module clock) or so


@pytest.mark.parametrize("faults", [(), (FaultConfig(module=2, after_s=3.0),)])
def test_a_restored_state_continues_to_the_bit(tmp_path, faults):
    path = program(tmp_path, EVERYTHING)
    scenario = _lattice(2, 6.0, seed=6, faults=faults, **_program(path))
    straight = Trial(scenario)
    straight.advance(6.0)
    trial = Trial(scenario)
    trial.advance(2.0)
    saved = trial.get_state()
    trial.advance(4.0)
    trial.set_state(saved)  # back to 2 s: each program's memory is put back
    trial.advance(6.0)
    assert trial.runtime.compiled
    reference, again = _outcome(straight), _outcome(trial)
    for key in ("qpos", "ticks", "duties", "colors"):
        assert np.array_equal(again[key], reference[key]), key
    for key in ("channel", "logs", "bad_crc"):
        assert again[key] == reference[key], key
    if faults:  # the restored module is still the failed one (a copy once lost the fault)
        assert again["duties"][1].tolist() == [0, 0]
        assert type(trial.runtime.controller(1)).__name__ == "FailedModule"
    pickle.dumps(saved)  # a program's state pickles within the process


def test_a_program_subclass_that_overrides_a_call_stays_in_python(tmp_path):
    class Counting(KilobotProgram):
        def message_rx(self, fw, data, distance_mm):
            self.count = getattr(self, "count", 0) + 1
            super().message_rx(fw, data, distance_mm)

    path = program(tmp_path, EVERYTHING)
    assert compiled_runtime.is_program(KilobotProgram(str(path)))
    ctrls = [Counting(str(path)) for _ in range(4)]
    rt = FirmwareRuntime(ctrls, [CAL] * 4, rows=2, cols=2, seed=0)
    assert "same compiled controller or a C program" in rt.compiled_unsupported()


def test_lamps_reach_programs_as_in_python(tmp_path):
    # each step hands every module its reading (runtime.set_lights); a program's loop
    # takes it at every tick, the tick's receptions before it see the one before
    from kilotwin.twin.scenario import LightConfig

    path = program(
        tmp_path,
        """
        static message_t out;
        static void rx(message_t *m, distance_measurement_t *d) {
            (void)m; (void)d;
            if ((kilo_ticks & 7) == 0) printf("rx %u %d\\n", kilo_ticks, get_ambientlight());
        }
        static message_t *tx(void) { out.crc = message_crc(&out); return &out; }
        static void tx_ok(void) {}
        void setup(void) { set_motors(kilo_turn_left, 0); }
        void loop(void) {
            if (kilo_ticks % 5 == 0) printf("loop %u %d\\n", kilo_ticks, get_ambientlight());
            if (get_ambientlight() > 300) set_motors(kilo_straight_left, kilo_straight_right);
            delay(200);
        }
        """
        + MAIN,
    )
    lamp = LightConfig(xy_m=(0.3, 1.0), height_m=0.3, reading=800.0)
    lit = _lattice(2, 8.0, seed=3, lights=(lamp,), **_program(path))
    compiled, python = _both(lit)
    a = _outcome(compiled)
    _assert_same(a, _outcome(python))
    readings = {int(line.split()[2]) for log in a["logs"] for line in log.splitlines()}
    assert len(readings) > 10  # the readings moved with the modules
    # the example that steers by them, too
    example = _lattice(2, 6.0, seed=1, lights=(lamp,), **_program(EXAMPLES / "move_to_light.c"))
    compiled, python = _both(example)
    _assert_same(_outcome(compiled), _outcome(python))


def test_a_light_set_by_hand_reaches_the_program_as_in_python(tmp_path):
    # a light set through firmware(m) less than a tick before the runtime compiles again
    # reaches the program at its tick (the compiled runtime takes the lights as it loads)
    path = program(
        tmp_path,
        """
        void setup(void) {}
        void loop(void) { if (kilo_ticks % 10 == 0) printf("%d\\n", get_ambientlight()); }
        int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
        """,
    )
    pos = 0.06 * np.indices((2, 3)).reshape(2, -1).T.astype(float)
    runs = []
    for compiled in (None, False):
        ctrls = [KilobotProgram(str(path)) for _ in range(6)]
        rt = FirmwareRuntime(ctrls, [CAL] * 6, rows=2, cols=3, seed=2, compiled=compiled)
        rt.advance(1.0, pos)
        rt.firmware(5).ambient_light = 455
        rt.advance(1.001, pos)  # less than a tick: the Python ticks need not reach module 6
        rt.advance(2.0, pos)
        rt.set_lights([100, 200, 300, 400, 500, 600])
        rt.advance(3.0, pos)
        assert rt.compiled == (compiled is None)
        runs.append([rt.controller(m).program_log for m in range(6)])
    assert runs[0] == runs[1]
    assert "455" in runs[0][5] and "455" not in runs[0][0] and "600" in runs[0][5]
    with pytest.raises(ValueError, match=r"readings: expected 6, got shape \(2,\)"):
        rt.set_lights([1, 2])
    for bad in (-1, 1024, 2.5, True):
        with pytest.raises(ValueError, match=r"readings: expected ints in 0\.\.1023"):
            rt.set_lights([1, 2, 3, 4, 5, bad])


def test_a_sleeping_programs_tick_time_is_kept_as_in_python(tmp_path):
    # a program that waits 500 ms at a time and has a message each time it may send:
    # runtime.c skips the ticks in between, and still keeps each module's last tick time
    # as the Python runtime (which runs them)
    path = program(
        tmp_path,
        """
        static message_t out;
        static message_t *tx(void) { out.crc = message_crc(&out); return &out; }
        void setup(void) {}
        void loop(void) { delay(500); }
        int main(void) { kilo_init(); kilo_message_tx = tx; kilo_start(setup, loop); return 0; }
        """,
    )
    compiled, python = _two_runtimes(path, 2, 2, seed=1, steps=301)
    assert [compiled.firmware(m).now_s for m in range(4)] == [
        python.firmware(m).now_s for m in range(4)
    ]


def test_a_reading_that_changes_every_step_is_seen_when_python_sees_it(tmp_path):
    # the reading changes each co-simulation step: a reception sees the reading the tick
    # before took, the loop its own tick's, and a program that sleeps still takes each
    path = program(
        tmp_path,
        """
        static message_t out;
        static void rx(message_t *m, distance_measurement_t *d) {
            (void)m; (void)d; printf("rx %u %d\\n", kilo_ticks, get_ambientlight());
        }
        static message_t *tx(void) { out.crc = message_crc(&out); return &out; }
        static void tx_ok(void) {}
        void setup(void) {}
        void loop(void) { printf("loop %u %d\\n", kilo_ticks, get_ambientlight()); delay(300); }
        """
        + MAIN,
    )

    def lights(rt, k):
        rt.set_lights([(7 * k + 3 * m) % 1024 for m in range(4)])

    runtimes = _two_runtimes(path, 2, 2, seed=4, steps=400, before_step=lights)
    logs = [[rt.controller(m).program_log for m in range(4)] for rt in runtimes]
    assert logs[0] == logs[1]
    assert all(log.count("rx ") > 10 and log.count("loop ") > 10 for log in logs[0])
