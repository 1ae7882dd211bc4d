"""Kilobot C programs on the firmware runtime: build, private globals, delay, messages, ARK."""

import functools
import gc
import multiprocessing
import pickle
import time
import weakref

import pytest

from kilotwin.controllers.c_build import (
    ProgramBuildError,
    build_program,
    find_compiler,
    local_headers,
)
from kilotwin.controllers.c_program import KilobotProgram, ProgramCrashed, encode_ark
from kilotwin.controllers.c_source import ProgramSource
from kilotwin.models.checks import ParameterError
from kilotwin.twin.channel import ChannelParams

from .kilolib_harness import MAIN, T_US, log_ints, program, run, runtime

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler (cc)")


def test_each_module_has_its_own_globals_and_calibration(tmp_path):
    path = program(
        tmp_path,
        """
        static uint16_t first_uid;  /* shared globals would all hold module 1's uid */
        static uint32_t passes;
        void setup(void) {
            if (first_uid == 0) first_uid = kilo_uid;
            set_color(RGB(first_uid & 3, (first_uid >> 2) & 3, 0));
            set_motors(kilo_straight_left + first_uid, kilo_turn_right);
        }
        void loop(void) { if (++passes == 20) printf("%u %u\\n", first_uid, passes); }
        int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
        """,
    )
    rt, ctrls, pos = runtime(path, 2, 3)
    run(rt, 2.0, pos)
    for m in range(6):
        uid = m + 1
        assert tuple(rt.colors()[m]) == (uid & 3, (uid >> 2) & 3, 0)
        assert tuple(rt.duties(2.0)[m]) == (80 + uid, 85)
        assert log_ints(ctrls[m]) == [[uid, 20]]


def test_loop_without_delay_runs_once_per_tick(tmp_path):
    path = program(
        tmp_path,
        """
        static uint32_t passes;
        void setup(void) {}
        void loop(void) { passes++; if (kilo_ticks == 100) printf("%u %u\\n", kilo_ticks, passes); }
        int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
        """,
    )
    rt, ctrls, pos = runtime(path, 1, 2)
    run(rt, 4.0, pos)
    for c in ctrls:
        assert log_ints(c) == [[100, 101]]  # ticks 0..100, setup and loop at tick 0


def test_delay_waits_on_the_module_clock(tmp_path):
    # delay(1000) five times, then delay(1) x 1000 (sub-tick delays add up, not round up)
    path = program(
        tmp_path,
        """
        void setup(void) {}
        void loop(void) {
            for (int k = 0; k < 5; ++k) { printf("%u\\n", kilo_ticks); delay(1000); }
            for (int k = 0; k < 1000; ++k) delay(1);
            printf("%u\\n", kilo_ticks);
            set_color(RGB(3, 3, 3));
            for (;;) delay(60000);
        }
        int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
        """,
    )
    rt, ctrls, pos = runtime(path, 1, 2)
    run(rt, 8.0, pos)
    # prints at 0..4 s, then 6 s (after delay(1000) and 1000 x delay(1)); kilolib's delay
    # busy-waits while the timer counts on: it returns with kilo_ticks the ticks that came
    # in that time, floor(t / 32.8 ms) (kilolib.c delay, TIMER0_COMPA_vect)
    expected = [j * 1_000_000 // T_US for j in (0, 1, 2, 3, 4, 6)]  # 0, 30, 60, 91, 121, 182
    for c in ctrls:
        assert [row[0] for row in log_ints(c)] == expected
    assert rt.colors().tolist() == [[3, 3, 3]] * 2


def test_messages_crc_and_tx_success(tmp_path):
    path = program(
        tmp_path,
        """
        static message_t out;
        static uint32_t heard[8], sent_ok, near_mm = 255;
        static void rx(message_t *m, distance_measurement_t *d) {
            if (m->type == NORMAL && m->crc == message_crc(m)) heard[m->data[0]]++;
            if (estimate_distance(d) < near_mm) near_mm = estimate_distance(d);
        }
        static message_t *tx(void) {
            out.type = NORMAL;
            out.data[0] = (uint8_t)kilo_uid;
            out.data[8] = 0x5a;
            out.crc = message_crc(&out);
            return &out;
        }
        static void tx_ok(void) { sent_ok++; }
        void setup(void) {}
        void loop(void) {
            if (kilo_ticks == 600)
                printf("%u %u %u %u %u %u\\n", heard[1], heard[2], heard[3], heard[4], sent_ok,
                       near_mm);
        }
        """
        + MAIN,
    )
    rt, ctrls, pos = runtime(path, 2, 2, channel_params=ChannelParams(loss_prob=0.0))
    run(rt, 21.0, pos)
    rows = [log_ints(c)[0] for c in ctrls]
    stats = rt.channel.stats
    assert stats.offered > 4 * 30 and stats.delivered > 0
    for m, row in enumerate(rows):
        assert row[m] == 0  # a module does not hear itself
        assert all(row[k] > 20 for k in range(4) if k != m)  # ~37 messages each in 19.7 s
        assert 30 <= row[5] <= 90  # nearest neighbour 6 cm: estimate about 60 mm
    # every success callback is a message that went on air (counts up to tick 600)
    assert all(30 <= row[4] <= 40 for row in rows)
    assert sum(row[4] for row in rows) <= stats.sent


def test_message_with_a_wrong_crc_is_not_sent(tmp_path):
    path = program(
        tmp_path,
        """
        static message_t out;
        static void rx(message_t *m, distance_measurement_t *d) { (void)m; (void)d; }
        static message_t *tx(void) { out.type = NORMAL; out.data[0] = 1; return &out; }
        static void tx_ok(void) {}
        void setup(void) {}
        void loop(void) {}
        """
        + MAIN,
    )
    rt, ctrls, pos = runtime(path, 1, 2)
    run(rt, 3.0, pos)
    assert rt.channel.stats.offered == 0
    assert all(c.bad_crc_messages > 0 for c in ctrls)


def test_ark_messages_reach_the_receive_callback(tmp_path):
    path = program(
        tmp_path,
        """
        static void rx(message_t *m, distance_measurement_t *d) {
            if (m->type == ARK)
                printf("%u %u %u %u %u\\n", kilo_ticks, m->data[0] | (m->data[1] << 8),
                       m->data[2], m->data[3], estimate_distance(d));
        }
        static message_t *tx(void) { return 0; }
        static void tx_ok(void) {}
        void setup(void) {}
        void loop(void) {}
        """
        + MAIN,
    )
    rt, ctrls, pos = runtime(path, 1, 3)
    run(rt, 1.0, pos)
    rt.send_ark(1, {"target": "right"})
    rt.broadcast_ark({"deform": True})
    _run_from = rt.time_s
    for k in range(1, 11):
        rt.advance(_run_from + 0.01 * k, pos)
    # from above: the overhead emitter saturates both readings, estimate_distance 33 mm
    assert [row[1:] for row in log_ints(ctrls[0])] == [[0xFFFF, 2, 1, 33]]
    assert [row[1:] for row in log_ints(ctrls[1])] == [[2, 1, 1, 33], [0xFFFF, 2, 1, 33]]
    assert [row[1:] for row in log_ints(ctrls[2])] == [[0xFFFF, 2, 1, 33]]


def test_encode_ark_layout_and_bad_keys():
    assert encode_ark({"target": "left"}, 7) == [bytes([7, 0, 1, 0, 0, 0, 0, 0, 0])]
    assert encode_ark({"deform": False}, 300) == [bytes([0xFF, 0xFF, 2, 0, 0, 0, 0, 0, 0])]
    with pytest.raises(ValueError, match="'speed' has no layout"):
        encode_ark({"speed": 3}, 1)
    with pytest.raises(ValueError, match="target: value 'up'"):
        encode_ark({"target": "up"}, 1)


def test_random_streams(tmp_path):
    path = program(
        tmp_path,
        """
        void setup(void) {
            uint8_t a = rand_soft(), b = rand_soft();
            rand_seed(9);
            uint8_t c = rand_soft();
            rand_seed(9);
            uint8_t d = rand_soft();
            printf("%u %u %u %u %u %u\\n", a, b, c, d, rand_hard(), rand_hard());
            printf("%d %d %d\\n", get_voltage(), get_temperature(), get_ambientlight());
        }
        void loop(void) {}
        int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
        """,
    )
    rows = []
    for seed in (3, 3, 4):
        rt, ctrls, pos = runtime(path, 1, 3, seed=seed)
        run(rt, 0.1, pos)
        rows.append([log_ints(c) for c in ctrls])
    assert rows[0] == rows[1]  # same seed, same draws
    soft = [r[0][:4] for m in rows[0] for r in [m]]
    assert all(s == soft[0] for s in soft)  # rand_soft: a fixed sequence in every module
    a, b, c, d = soft[0]
    assert c == d and a != b
    hard = [tuple(m[0][4:]) for m in rows[0]]
    assert len(set(hard)) == 3  # rand_hard: each module its own stream
    assert hard != [tuple(m[0][4:]) for m in rows[2]]  # ... from the trial's seed
    assert rows[0][0][1] == [700, 292, 0]


def test_main_that_returns_stops_theprogram(tmp_path):
    path = program(
        tmp_path,
        """
        int main(void) { kilo_init(); set_color(RGB(2, 0, 0)); delay(200); return 0; }
        """,
    )
    rt, ctrls, pos = runtime(path, 1, 2)
    run(rt, 1.0, pos)
    assert all(c.finished for c in ctrls)
    assert rt.colors().tolist() == [[2, 0, 0]] * 2


def test_state_restores_bit_identically_and_pickles_within_the_process(tmp_path):
    # globals, the coroutine's stack (mid-delay) and rand_hard's state all come back
    path = program(
        tmp_path,
        """
        static uint32_t passes;
        void setup(void) {}
        void loop(void) {
            passes++;
            set_color(RGB(rand_hard() & 3, passes & 3, 0));
            set_motors(rand_hard(), rand_hard());
            delay(70 + (rand_hard() & 63));
            printf("%u %u\\n", kilo_ticks, passes);
        }
        int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
        """,
    )
    rt, ctrls, pos = runtime(path, 2, 2, seed=5)
    run(rt, 2.0, pos)
    saved = rt.get_state()
    blob = pickle.dumps(rt.get_state())
    steps = [2.0 + 0.01 * k for k in range(1, 301)]

    def go_on():
        out = []
        for t in steps:
            rt.advance(t, pos)
            out.append((rt.colors().tolist(), rt.duties(t).tolist()))
        return out, [rt.controller(m).program_log for m in range(4)]

    first = go_on()
    rt.set_state(saved)
    assert go_on() == first
    rt.set_state(pickle.loads(blob))
    assert go_on() == first
    assert first[0][0] != first[0][-1]  # the program did change things meanwhile


def test_a_state_outlives_no_trial(tmp_path):
    path = program(tmp_path, "int main(void) { kilo_init(); for (;;) delay(1000); }\n")
    rt, ctrls, pos = runtime(path, 2, 2)
    run(rt, 0.5, pos)
    blob = pickle.dumps(rt.get_state())
    lib = weakref.ref(ctrls[0]._lib)
    del rt, ctrls
    gc.collect()
    assert lib() is None  # the module copies are unloaded with their trial
    with pytest.raises(ValueError, match="restores only into the trial that saved it"):
        pickle.loads(blob)


def test_build_is_cached_by_content(tmp_path):
    path = program(tmp_path, "int main(void) { return 0; }\n")
    first = build_program(path)
    mtime = first.stat().st_mtime_ns
    assert build_program(path) == first and first.stat().st_mtime_ns == mtime
    assert build_program(path, ("-DX=1",)) != first
    path.write_text(path.read_text() + "/* changed */\n")
    assert build_program(path) != first


def test_local_headers_are_found_as_the_compiler_finds_them(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.h").write_text('#include "sub/b.h"\n#if 0\n#include "missing.h"\n#endif\n')
    (tmp_path / "sub" / "b.h").write_text('#include "c.h"\n')  # beside b.h first
    (tmp_path / "sub" / "c.h").write_text("#define C 1\n")
    (tmp_path / "d.h").write_text("#define D 1\n")
    path = program(tmp_path, '#include "a.h"\n  #  include <d.h>\nint main(void){return 0;}\n')
    found = [h.relative_to(tmp_path).as_posix() for h in local_headers(path)]
    assert found == ["a.h", "d.h", "sub/b.h", "sub/c.h"]  # kilolib.h, debug.h: not the folder's
    assert [rel for rel, _ in ProgramSource.read(path).headers] == found
    build_program(path)  # what was found is what cc needs: it compiles


def test_a_changed_local_header_rebuilds(tmp_path):
    header = tmp_path / "speed.h"
    header.write_text("#define SPEED 40\n")
    path = program(tmp_path, '#include "speed.h"\nint main(void){return SPEED - 40;}\n')
    first = build_program(path)
    header.write_text("#define SPEED 41\n")
    second = build_program(path)
    assert second != first and second.is_file()
    header.write_text("#define SPEED )\n")  # a stale object would hide this error
    with pytest.raises(ProgramBuildError, match="does not compile"):
        build_program(path)
    header.write_text("#define SPEED 40\n")
    assert build_program(path) == first  # back to the first content: the first object


def test_compile_errors_show_file_and_line(tmp_path):
    path = program(tmp_path, "void setup(void) {\n  set_motors(1, 2)\n}\n", name="broken.c")
    with pytest.raises(ProgramBuildError) as err:
        build_program(path)
    text = str(err.value)
    assert "does not compile" in text and "broken.c:4:" in text  # 2 include lines + line 2
    assert isinstance(err.value, ParameterError)


def test_bad_controller_params_are_named():
    with pytest.raises(ParameterError, match="controller_params.program: expected the path"):
        KilobotProgram()
    with pytest.raises(ParameterError, match="controller_params.cflags: expected a list"):
        KilobotProgram("x.c", cflags="-O3")
    with pytest.raises(ParameterError, match="controller_params.cpu_budget_s"):
        KilobotProgram("x.c", cpu_budget_s=0)
    # the scenario's bounds, one coding (controllers/program_params.py): 1 GiB at most
    with pytest.raises(ParameterError, match=r"controller_params.stack_kib: .*16\.\.1048576"):
        KilobotProgram("x.c", stack_kib=2**21)


def test_missing_program_and_missing_compiler(tmp_path, monkeypatch):
    with pytest.raises(ProgramBuildError, match="controller_params.program: no such file"):
        build_program(tmp_path / "nope.c")
    path = program(tmp_path, "int main(void) { return 0; }\n")
    monkeypatch.setenv("CC", "no-such-compiler-kilotwin")
    with pytest.raises(ProgramBuildError, match="no C compiler found"):
        build_program(path)


def test_every_wrapped_call_has_its_wrapper_in_kilolib_twin_and_no_wrapper_is_unlinked():
    """c_build.WRAPPED (the -Wl,--wrap= list) and kilolib_twin.c's __wrap_ functions are
    two lists of one set: a name in one only would go unwrapped or unlinked."""
    import re
    from pathlib import Path

    from kilotwin.controllers import c_build

    text = (Path(c_build.__file__).parent / "kilolib" / "kilolib_twin.c").read_text()
    text = re.sub(r"#define KT_(WRAPPED|NO_HANDLER)\(.*?\n(?:.*\\\n)*.*\n", "", text)
    in_c = set(re.findall(r"^KT_WRAPPED\(\s*[^,]+,\s*(\w+)", text, re.M))
    in_c |= set(re.findall(r"^KT_NO_HANDLER\((\w+)\)", text, re.M))
    in_c |= set(re.findall(r"^\w[\w *]*\b__wrap_(\w+)\s*\(", text, re.M))
    assert in_c == set(c_build.WRAPPED)


BUSY_TICKS = """
static volatile uint32_t sink;
void setup(void) {}
void loop(void) {  /* about a millisecond of work each tick: far less than the budget */
    for (uint32_t i = 0; i < 1500000; ++i) sink += i * kilo_ticks;
    if (kilo_ticks == 150) printf("%u\\n", kilo_ticks);
    if (kilo_uid == 2 && kilo_ticks == 160) for (;;) sink++;  /* then one call that never ends */
}
int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
"""
SMALL_BUDGET = functools.partial(KilobotProgram, cpu_budget_s=0.05)


def test_the_cpu_budget_is_per_call_not_per_run(tmp_path):
    # 4 modules x 150 ticks of about 1 ms each: far more CPU in all than the 0.05 s budget,
    # which only the endless call at tick 160 uses up in one call
    rt, ctrls, pos = runtime(program(tmp_path, BUSY_TICKS), 2, 2, cls=SMALL_BUDGET)
    cpu = time.process_time()
    with pytest.raises(ProgramCrashed, match=r"module 2: .* ran 0.05 s of CPU in one call"):
        run(rt, 6.0, pos)
    assert time.process_time() - cpu > 0.3  # the ticks' work: many budgets in all
    assert [log_ints(c) for c in ctrls] == [[[150]]] * 4


def _child_runs_into_the_budget(path: str, out) -> None:
    rt, _, pos = runtime(path, 1, 2, cls=SMALL_BUDGET)
    try:
        run(rt, 6.0, pos)
        out.put("no crash")
    except ProgramCrashed as err:
        out.put(str(err))


def test_a_forked_process_has_its_own_watchdog(tmp_path):
    path = str(program(tmp_path, BUSY_TICKS))
    rt, _, pos = runtime(path, 1, 1, cls=SMALL_BUDGET)  # the parent's guard and timer first
    run(rt, 0.1, pos)
    context = multiprocessing.get_context("fork")
    out = context.Queue()
    child = context.Process(target=_child_runs_into_the_budget, args=(path, out))
    child.start()
    try:
        said = out.get(timeout=30)
    finally:
        child.kill()  # a child whose watchdog did not run would loop for ever
        child.join(10)
    assert said.startswith("module 2: ") and "ran 0.05 s of CPU in one call" in said
