"""Kilobot C programs in the twin: the shipped examples in a 2 x 2 lattice, and the CLI."""

import dataclasses
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from kilotwin.cli import main
from kilotwin.controllers.c_build import find_compiler
from kilotwin.models.checks import ParameterError
from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin
from kilotwin.twin.trial import Trial

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler (cc)")

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "kilobot"
BLINK = EXAMPLES / "blink_forward.c"
GRADIENT = EXAMPLES / "gradient_follow.c"
GREEN, RED, OFF = (0, 1, 0), (1, 0, 0), (0, 0, 0)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("KILOTWIN_CACHE", str(tmp_path_factory.getbasetemp() / "kilotwin-cache"))


def _straight(seconds, seed=0, **changes):
    return builtin("straight", 2, 2).replace(duration_s=seconds, seed=seed, **changes)


def _program(path):
    return {"controller": "program", "controller_params": {"program": str(path)}}


def test_blink_forward_drives_as_open_loop_and_blinks():
    # the program's motor commands are open-loop's (spin-up, calibrated duties at tick 0):
    # the same trajectory to the bit; its LED goes green/off every 500 ms of module clock
    prog = run(_straight(10.0, **_program(BLINK)))
    ref = run(_straight(10.0, controller="open-loop"))
    for key in ("t_s", "x_m", "y_m", "heading_rad"):
        np.testing.assert_array_equal(prog.trajectory[key], ref.trajectory[key])
    assert prog.summary["speed_m_s"] == pytest.approx(0.006, abs=0.0005)  # the arena pace
    led = prog.trajectory["led_rgb"]  # (T, 4, 3), tracker samples every 0.5 s
    t = prog.trajectory["t_s"]
    assert led.shape == (len(t), 4, 3)
    # kilolib's delay(500) returns 500 ms of module clock later, and the program goes on at
    # the last tick at or before then (kilo_ticks counts the ticks that came during it):
    # the j-th colour change at tick floor(j * 500 ms / period) of the module's clock
    runtime = Trial(_straight(10.0, **_program(BLINK))).runtime
    period_us = round(1e6 * runtime.params.tick_period_s)  # c_program.py: the program's
    for m in range(4):
        phase, period = runtime.tick_phase_s[m], runtime.tick_period_s[m]
        changes = [phase + (j * 500_000 // period_us) * period for j in range(1, 22)]
        for k in range(1, len(t)):  # a sample shows the ticks up to one co-sim step before it
            done = sum(c <= t[k] - 0.01 + 1e-9 for c in changes)
            assert tuple(led[k, m]) == (GREEN if done % 2 == 0 else OFF), (m, t[k])


def test_gradient_follow_in_a_2x2_lattice():
    prog = run(_straight(20.0, **_program(GRADIENT)))
    ref = run(_straight(20.0, controller="open-loop"))
    led = prog.trajectory["led_rgb"]
    # every module hears module 1 (neighbours 7.1 cm, diagonal 10 cm, range about 15 cm);
    # the gradient shows after its first 2 s window
    assert [tuple(c) for c in led[-1]] == [RED, GREEN, GREEN, GREEN]
    assert prog.summary["channel"]["delivered"] > 200
    # it drives only once it hears a neighbour: at most the first message's delay later
    com = lambda r: r.trajectory["x_m"][-1].mean() - r.trajectory["x_m"][0].mean()  # noqa: E731
    lag_m = com(ref) - com(prog)
    assert 0.0 < lag_m < 0.006  # less than 1 s at the arena pace, 0.6 cm/s
    assert com(prog) > 0.10  # 0.114 m in 20 s


def test_programs_are_deterministic():
    a = run(_straight(6.0, seed=3, **_program(GRADIENT)))
    b = run(_straight(6.0, seed=3, **_program(GRADIENT)))
    c = run(_straight(6.0, seed=4, **_program(GRADIENT)))
    for key in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key])
    assert a.summary["channel"] == b.summary["channel"]
    assert not np.array_equal(a.trajectory["x_m"], c.trajectory["x_m"])


def test_cli_run_with_a_program(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "straight", "--size", "2x2", "--duration", "6", "--quiet"]
    assert main([*argv, "--program", str(GRADIENT), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "program" and summary["status"] == "timeout"
    copy = out / "program" / GRADIENT.name  # the source that ran, named relative to out
    assert copy.read_bytes() == GRADIENT.read_bytes()
    scenario = json.loads((out / "scenario.json").read_text())
    assert scenario["controller_params"] == {"program": f"program/{GRADIENT.name}"}
    assert np.load(out / "trajectory.npz")["led_rgb"].shape == (13, 4, 3)
    logs = sorted(p.name for p in (out / "program_log").iterdir())
    assert logs == ["module_02.txt", "module_03.txt", "module_04.txt"]  # module 1 never changes
    assert "gradient 1 (nearest neighbour" in (out / "program_log" / "module_04.txt").read_text()


def test_cli_reports_a_program_that_does_not_compile(tmp_path, capsys):
    bad = tmp_path / "bad.c"
    bad.write_text("#include <kilolib.h>\nint main(void) { kilo_start(setup, loop); }\n")
    argv = ["run", "straight", "--size", "2x2", "--duration", "1", "--quiet", "--out"]
    assert main([*argv, str(tmp_path / "r"), "--program", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "does not compile" in err and "bad.c:2:" in err and "setup" in err
    assert main([*argv, str(tmp_path / "r"), "--program", str(bad), "--controller", "rule"]) == 2
    assert "--program and --controller" in capsys.readouterr().err


CRASHES = {
    "segv": (
        "void setup(void) {}\n"
        "void loop(void) { if (kilo_uid == 3 && kilo_ticks == 40) *(volatile int *)0 = 1; }\n",
        3,
        "crashed (SIGSEGV)",
    ),
    "abort_in_rx": (
        "#include <stdlib.h>\n"
        "static message_t m;\n"
        "static void rx(message_t *x, distance_measurement_t *d) { if (kilo_uid == 2) abort(); }\n"
        "static message_t *tx(void) { m.type = NORMAL; m.crc = message_crc(&m); return &m; }\n"
        "void setup(void) { kilo_message_rx = rx; kilo_message_tx = tx; }\n"
        "void loop(void) {}\n",
        2,
        "crashed (SIGABRT): called abort()",
    ),
    "failed_assert": (  # glibc's own abort: the signal itself
        "#include <assert.h>\nvoid setup(void) {}\nvoid loop(void) { assert(kilo_uid != 4); }\n",
        4,
        "crashed (SIGABRT)",
    ),
    "stack_overflow": (
        "static int deep(int n) { volatile char b[1024]; b[0] = (char)n;\n"
        "  return n <= 0 ? b[0] : deep(n - 1) + b[0]; }\n"
        "void setup(void) {}\n"
        "void loop(void) { if (kilo_uid == 4 && kilo_ticks == 10) set_color(deep(1000000)); }\n",
        4,
        "crashed (SIGSEGV)",
    ),
    "stack_top_write": (  # past the top of the program's stack: the guard page above it
        "void setup(void) {}\n"
        "void loop(void) { volatile char here = 0; if (kilo_uid == 3 && kilo_ticks == 7)\n"
        "  for (volatile char *p = &here;; p += 64) *p = 1; }\n",
        3,
        "crashed (SIGSEGV)",
    ),
    # a program may not end or signal the process: each ends its own module's program
    "exit": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 2) exit(7); }\n",
        2,
        "called exit(7)",
    ),
    "exit_0_in_setup": (
        "void setup(void) { if (kilo_uid == 4) exit(0); }\nvoid loop(void) {}\n",
        4,
        "called exit(0)",
    ),
    "_exit": (
        "void setup(void) {}\n"
        "void loop(void) { if (kilo_uid == 1 && kilo_ticks == 9) _exit(5); }\n",
        1,
        "called _exit(5)",
    ),
    "_Exit": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 3) _Exit(1); }\n",
        3,
        "called _exit(1)",
    ),
    "abort": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 2) abort(); }\n",
        2,
        "crashed (SIGABRT): called abort()",
    ),
    "raise_sigkill": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 2) raise(SIGKILL); }\n",
        2,
        "raised SIGKILL against its own process (stopped before it was sent)",
    ),
    "kill_self": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 4) kill(getpid(), SIGTERM); }\n",
        4,
        "raised SIGTERM against its own process (stopped before it was sent)",
    ),
    "syscall_exit_group": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 1) syscall(SYS_exit_group, 3); }\n",
        1,
        "called _exit(3)",
    ),
    "blocks_every_signal_and_loops": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 2 && kilo_ticks == 5) {\n"
        "  sigset_t all; sigfillset(&all); sigprocmask(SIG_BLOCK, &all, 0);\n"
        "  signal(SIGVTALRM, SIG_IGN); for (;;) ; } }\n",
        2,
        "ran 0.2 s of CPU in one call without waiting (a loop without delay()?)",
    ),
    "ignores_the_budget_signal_and_loops": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 4 && kilo_ticks == 5) {\n"
        "  sigignore(SIGVTALRM); sigset(SIGVTALRM, SIG_IGN); sigsetmask(-1);\n"
        "  struct sigaction sa = {0}; sa.sa_handler = SIG_IGN; sigaction(SIGVTALRM, &sa, 0);\n"
        "  for (;;) ; } }\n",
        4,
        "ran 0.2 s of CPU in one call without waiting (a loop without delay()?)",
    ),
    "disarms_every_timer_and_loops": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 3 && kilo_ticks == 5) {\n"
        "  struct itimerspec zero = {{0, 0}, {0, 0}};\n"
        "  for (long id = 0; id < 64; ++id) {\n"
        "    timer_settime((timer_t)id, 0, &zero, 0); timer_delete((timer_t)id);\n"
        "    syscall(SYS_timer_settime, id, 0, &zero, 0); }\n"
        "  for (;;) ; } }\n",
        3,
        "ran 0.2 s of CPU in one call without waiting (a loop without delay()?)",
    ),
    "sleep": (
        "void setup(void) {}\nvoid loop(void) { if (kilo_uid == 3) sleep(100); }\n",
        3,
        "called sleep(), which waits in real time (use delay())",
    ),
    "busy_wait": (
        "void setup(void) {}\n"
        "void loop(void) { if (kilo_uid == 1 && kilo_ticks == 5) while (kilo_ticks < 10) ; }\n",
        1,
        "ran 0.2 s of CPU in one call without waiting (a loop without delay()?)",
    ),
}


@pytest.mark.parametrize("case", sorted(CRASHES))
def test_a_crashing_program_ends_the_trial_and_keeps_its_data(tmp_path, case):
    body, module, what = CRASHES[case]
    path = tmp_path / f"{case}.c"
    path.write_text(
        "#define _GNU_SOURCE\n#include <kilolib.h>\n#include <signal.h>\n#include <stdlib.h>\n"
        "#include <unistd.h>\n#include <time.h>\n"
        "#include <sys/syscall.h>\n"
        + body
        + "int main(void) { kilo_init(); kilo_start(setup, loop); }\n"
    )
    params = {"program": str(path), "cpu_budget_s": 0.2}
    out = tmp_path / "run"
    result = run(_straight(5.0, controller="program", controller_params=params), out)
    assert result.status == "program-crashed"
    assert result.message.startswith(f"module {module}: program {path} {what} at t = ")
    crash = [e for e in result.events if e["kind"] == "program-crashed"]
    assert len(crash) == 1 and crash[0]["module"] == module
    assert result.message.startswith(f"module {module}: program {path} {crash[0]['cause']}")
    assert 0.0 < crash[0]["t_s"] < 2.0
    t = result.trajectory["t_s"]
    assert t[-1] == crash[0]["t_s"]  # sampled at the crash
    assert np.load(out / "trajectory.npz")["x_m"].shape == (len(t), 4)
    # the process goes on: the next trial runs
    assert run(_straight(1.0, **_program(BLINK))).status == "timeout"


def test_cli_exits_3_on_a_crashed_program(tmp_path, capsys):
    path = tmp_path / "crash.c"
    path.write_text(
        "#include <kilolib.h>\n"
        "int main(void) { kilo_init(); if (kilo_uid == 2) *(volatile int *)8 = 0; delay(9000); }\n"
    )
    argv = ["run", "straight", "--size", "2x2", "--duration", "2", "--quiet", "--out"]
    assert main([*argv, str(tmp_path / "r"), "--program", str(path)]) == 3
    assert "program-crashed: module 2: program" in capsys.readouterr().out


def test_cli_exits_3_with_the_record_kept_when_a_program_calls_exit_0(tmp_path, capsys):
    path = tmp_path / "leave.c"
    path.write_text(
        "#include <kilolib.h>\n#include <stdlib.h>\n"
        "int main(void) { kilo_init(); delay(500); if (kilo_uid == 3) exit(0); delay(9000); }\n"
    )
    out = tmp_path / "r"
    argv = ["run", "straight", "--size", "2x2", "--duration", "2", "--quiet", "--out", str(out)]
    assert main([*argv, "--program", str(path)]) == 3
    said = capsys.readouterr().out
    assert f"program-crashed: module 3: program {path} called exit(0) at t = " in said
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "program-crashed"
    assert 0.5 <= summary["simulated_s"] < 0.6  # the crash's step: just after 500 ms


def _run_logs(path, out, duration_s: float = 3.0):
    """Run the 2 x 2 straight trial with the program at ``path``: its result and the four
    modules' program logs."""
    result = run(_straight(duration_s, **_program(path)), out)
    logs = [(out / "program_log" / f"module_{k:02d}.txt").read_text() for k in range(1, 5)]
    return result, logs


def test_timers_and_fork_are_refused_and_the_trial_goes_on(tmp_path):
    # an ITIMER_REAL of 1 ms or alarm(1) would end the process with SIGALRM in the twin's
    # own code; fork would run the twin on in a second process
    path = tmp_path / "timers.c"
    path.write_text(
        "#include <kilolib.h>\n#include <debug.h>\n#include <signal.h>\n#include <unistd.h>\n"
        "#include <sys/time.h>\n"
        "void setup(void) {\n"
        "  struct itimerval t = {{0, 1000}, {0, 1000}};\n"
        "  int it = setitimer(ITIMER_REAL, &t, 0), vt = setitimer(ITIMER_VIRTUAL, &t, 0);\n"
        '  printf("setitimer %d %d alarm %u fork %d\\n", it, vt, alarm(1), (int)fork());\n'
        "}\n"
        "void loop(void) { delay(100); }\n"
        "int main(void) { kilo_init(); kilo_start(setup, loop); }\n"
    )
    result, logs = _run_logs(path, tmp_path / "run")
    assert result.status == "timeout"
    assert logs == ["setitimer -1 -1 alarm 0 fork -1\n"] * 4


def test_a_printf_flood_is_capped_per_module_per_second(tmp_path):
    # 2000 lines per pass of loop (about 30 kB per tick), with and without debug.h
    for header in ("#include <debug.h>", "#include <stdio.h>"):
        path = tmp_path / "flood.c"
        path.write_text(
            f"#include <kilolib.h>\n{header}\n"
            "void setup(void) {}\n"
            'void loop(void) { for (int i = 0; i < 2000; i++) printf("line %04d\\n", i);'
            ' puts("end"); }\n'
            "int main(void) { kilo_init(); kilo_start(setup, loop); }\n"
        )
        out = tmp_path / "run"
        result, logs = _run_logs(path, out)
        assert result.status == "timeout"
        from kilotwin.controllers.c_program import LOG_BYTES_PER_S

        for text in logs:
            assert text.count("[kilotwin: printf over") == 1  # one note, not a flood
            kept = "".join(x for x in text.splitlines(True) if not x.startswith("[kilotwin"))
            # one second's burst, then the rate over the 3 s (whole lines only)
            assert 3 * LOG_BYTES_PER_S < len(kept) <= 4 * LOG_BYTES_PER_S
            assert kept.startswith("line 0000\nline 0001\n")
            dropped = int(text.rsplit("[kilotwin: ", 1)[1].split()[0])
            assert dropped > 90 * 2000  # nearly every call of the 92 ticks
        shutil.rmtree(out)


@pytest.mark.parametrize(
    "flag", ["-o/tmp/x.so", "-Wl,-rpath,/tmp", "-include/etc/passwd", "-fplugin=x.so", "-DX\x00"]
)
def test_cflags_other_than_macros_and_levels_are_refused(tmp_path, flag):
    from kilotwin.models.checks import ParameterError

    scenario = _straight(
        1.0,
        controller="program",
        controller_params={"program": str(BLINK), "cflags": ["-DA=1", flag]},
    )
    with pytest.raises(
        ParameterError, match=r"controller_params\.cflags\[1\]: .*(is not allowed|without NUL)"
    ):
        run(scenario)


def test_cflags_macros_levels_and_warnings_are_accepted():
    params = {"program": str(BLINK), "cflags": ["-DA=1", "-UB", "-O0", "-Werror", "-Wno-unused"]}
    assert run(_straight(1.0, controller="program", controller_params=params)).status == "timeout"


def _has_asan():
    from kilotwin.controllers.c_build import ProgramBuildError, asan_preload

    try:
        return bool(asan_preload())
    except ProgramBuildError:
        return False


MEMORY_ERRORS = {
    "global": (
        "int a[4];\nvoid loop(void) {\n  if (kilo_uid == 2 && kilo_ticks == 20)"
        " a[kilo_uid + 4] = 42;\n}\n",
        2,
        "global-buffer-overflow write of 4 bytes in loop at {name}:5 past global 'a'",
    ),
    "heap_after_free": (
        "#include <stdlib.h>\nvoid loop(void) {\n  if (kilo_uid == 3 && kilo_ticks == 9)"
        " { char *p = malloc(8); free(p); set_color(p[1]); }\n}\n",
        3,
        "heap-use-after-free read of 1 bytes in loop at {name}:5",
    ),
}


@pytest.mark.skipif(not _has_asan(), reason="needs the compiler's AddressSanitizer runtime")
@pytest.mark.parametrize("case", sorted(MEMORY_ERRORS))
def test_check_memory_names_the_module_the_error_and_the_line(tmp_path, capfd, case):
    body, module, what = MEMORY_ERRORS[case]
    path = tmp_path / f"{case}.c"
    path.write_text(
        "#include <kilolib.h>\nvoid setup(void) {}\n"
        + body
        + "int main(void) { kilo_init(); kilo_start(setup, loop); }\n"
    )
    out = tmp_path / "r"
    argv = ["run", "straight", "--size", "2x2", "--duration", "2", "--quiet", "--out", str(out)]
    assert main([*argv, "--program", str(path), "--check-memory"]) == 3
    said = capfd.readouterr()
    expected = what.format(name=path.name)
    assert f"program-crashed: module {module}: program {path} made a memory error " in said.out
    assert expected in said.out, said.out
    assert "ERROR: AddressSanitizer" in said.err  # its whole report too
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "program-crashed" and summary["simulated_s"] < 1.0
    # without the option the same program runs on unnoticed (the write lands in its memory)
    assert main([*argv, "--program", str(path)]) == 0


def test_check_memory_is_for_programs_only(tmp_path, capsys):
    argv = ["run", "straight", "--size", "2x2", "--duration", "1", "--quiet", "--check-memory"]
    assert main([*argv, "--out", str(tmp_path / "r")]) == 2
    assert "--check-memory: checks a C program's memory" in capsys.readouterr().err


def test_an_fmu_runs_a_program_as_the_direct_run_does(tmp_path):
    from fmpy import simulate_fmu

    from kilotwin.twin.fmu.session import TwinSession

    out = tmp_path / "blink.fmu"
    argv = ["export-fmu", "--scenario", "straight", "--size", "2x2", "--duration", "3"]
    assert main([*argv, "--program", str(GRADIENT), "--out", str(out)]) == 0
    res = simulate_fmu(str(out), stop_time=3.0, output_interval=0.5)
    session = TwinSession(_straight(3.0, **_program(GRADIENT)))
    com = [session.outputs["com_x_m"]]
    for _ in range(6):
        session.advance(0.5)
        com.append(session.outputs["com_x_m"])
    np.testing.assert_array_equal(res["com_x_m"], com)
    assert com[-1] > com[0]  # it moved once it heard its neighbours


HOPS = EXAMPLES / "gradient_hops.c"


def _hops(result, out):
    """Each module's last "hops N" line (modules named by kilo_uid), row-major."""
    logs = {p.name: p.read_text().split() for p in (out / "program_log").iterdir()}
    return {name: int(words[-1]) for name, words in logs.items()}


@pytest.mark.parametrize(
    ("lattice", "expected"),
    [
        ({"first_id": 0}, [0, 1, 2, 1, 2, 3, 2, 3, 4]),  # the seed at a corner: row + col
        ({"ids": (1, 2, 3, 4, 0, 5, 6, 7, 8)}, [2, 1, 2, 1, 0, 1, 2, 1, 2]),  # at the centre
    ],
)
def test_gradient_from_id_0_gives_each_module_its_hop_count(tmp_path, lattice, expected):
    base = builtin("straight", 3, 3)
    scenario = base.replace(
        duration_s=20.0, lattice=dataclasses.replace(base.lattice, **lattice), **_program(HOPS)
    )
    out = tmp_path / "run"
    result = run(scenario, out)
    uids = scenario.lattice.module_uids()
    hops = _hops(result, out)
    assert [hops[f"module_{u:02d}.txt"] for u in uids] == expected


def test_module_ids_are_checked_naming_the_key():
    base = builtin("straight", 2, 2).replace(**_program(BLINK))
    cases = {
        "lattice.ids: expected 4 IDs": {"ids": (0, 1, 2)},
        "lattice.ids[2]: 1 is also lattice.ids[1]": {"ids": (0, 1, 1, 3)},
        "lattice.ids[3]: expected an integer 0..65535, got 70000": {"ids": (0, 1, 2, 70000)},
        "lattice.first_id: expected 0..65532": {"first_id": 65534},
        "lattice.first_id, lattice.ids: give one": {"first_id": 0, "ids": (0, 1, 2, 3)},
    }
    for message, change in cases.items():
        bad = base.replace(lattice=dataclasses.replace(base.lattice, **change))
        with pytest.raises(ParameterError, match=re.escape(message)):
            bad.validate()
    rule = base.replace(controller="rule", controller_params={})
    with pytest.raises(ParameterError, match="controller 'rule' numbers the modules"):
        rule.replace(lattice=dataclasses.replace(base.lattice, first_id=0)).validate()
    assert base.lattice.module_uids() == [1, 2, 3, 4]
    assert dataclasses.replace(base.lattice, first_id=0).module_uids() == [0, 1, 2, 3]


SYNC = EXAMPLES / "sync_flash.c"


def _order_parameter(flashes: list[list[int]], tick: int, period: int) -> float:
    """Kuramoto's r at ``tick``: each module's phase from its last flash, |mean e^(i phase)|."""
    phases = [2 * np.pi * (tick - max(f for f in fl if f <= tick)) / period for fl in flashes]
    return float(abs(np.mean(np.exp(1j * np.array(phases)))))


@pytest.mark.slow
def test_sync_flash_synchronises_a_5x5_within_60_s(tmp_path):
    # modules start at random phases (rand_hard) and pull their flashes together from the
    # phases their neighbours send; the order parameter of the flashes passes 0.9
    scenario = builtin("straight", 5, 5).replace(duration_s=60.0, **_program(SYNC))
    out = tmp_path / "run"
    run(scenario, out)
    logs = [(out / "program_log" / f"module_{k:02d}.txt").read_text() for k in range(1, 26)]
    flashes = [[int(line.split()[1]) for line in log.splitlines()] for log in logs]
    assert _order_parameter(flashes, 60, 50) < 0.6  # 2 s in: still scattered
    assert _order_parameter(flashes, 1800, 50) > 0.9  # 59 s in (measured: 0.996)


def test_speaker_and_listeners_share_one_program_by_id(tmp_path):
    # the module with ID 0 speaks (its own message type), the others hear its count
    base = builtin("straight", 2, 2)
    scenario = base.replace(
        duration_s=10.0,
        lattice=dataclasses.replace(base.lattice, first_id=0),
        **_program(EXAMPLES / "speaker_listener.c"),
    )
    out = tmp_path / "run"
    result = run(scenario, out)
    assert not (out / "program_log" / "module_00.txt").exists()  # the speaker hears no one
    for uid in (1, 2, 3):
        heard = [
            line.split()
            for line in (out / "program_log" / f"module_{uid:02d}.txt").read_text().splitlines()
        ]
        counts = [int(h[1]) for h in heard]
        assert len(counts) >= 15 and counts == sorted(set(counts))  # about 2 a second
        assert all(60 <= int(h[2]) <= 115 for h in heard)  # 7.1 cm, or 10 cm diagonally
    led = result.trajectory["led_rgb"][-1]
    assert [tuple(c) for c in led[1:]] == [(0, 1, 0)] * 3  # listeners hearing: green


LIGHT_READER = """
#include <kilolib.h>
#include <debug.h>
void setup(void) { printf("%d\\n", get_ambientlight()); }
void loop(void) { if (kilo_ticks == 60) printf("%d\\n", get_ambientlight()); }
int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
"""


def test_get_ambientlight_reads_the_scenarios_lamps(tmp_path):
    from kilotwin.twin.scenario import LightConfig, ambient_light

    prog = tmp_path / "light.c"
    prog.write_text(LIGHT_READER)
    base = builtin("straight", 2, 2).replace(duration_s=3.0, **_program(prog))
    out = tmp_path / "dark"
    run(base, out)
    logs = [(out / "program_log" / f"module_{k:02d}.txt").read_text().split() for k in (1, 2, 3, 4)]
    assert logs == [["0", "0"]] * 4  # no lamp: 0, as before
    lamp = LightConfig(xy_m=(0.3, 1.0), height_m=0.3, reading=800.0)
    out = tmp_path / "lit"
    result = run(base.replace(lights=(lamp,)), out)
    read = [
        [int(v) for v in (out / "program_log" / f"module_{k:02d}.txt").read_text().split()]
        for k in (1, 2, 3, 4)
    ]
    start = np.column_stack([result.trajectory["x_m"][0], result.trajectory["y_m"][0]])
    assert [r[0] for r in read] == ambient_light((lamp,), start)  # setup reads it too
    nearest = int(np.argmin(np.hypot(start[:, 0] - 0.3, start[:, 1] - 1.0)))
    assert max(r[1] for r in read) == read[nearest][1] and 0 < read[nearest][1] < 800
    # two lamps add; the reading is a 10-bit ADC's
    assert ambient_light((lamp, lamp), np.array([[0.3, 1.0]])) == [1023]
    with pytest.raises(ParameterError, match=r"lights\[0\]\.height_m"):
        base.replace(lights=(LightConfig(height_m=0.0),)).validate()


@pytest.mark.slow
def test_move_to_light_reaches_the_lamp(tmp_path):
    # one module, 0.5 m from a lamp: turning one way while the light grows, the other
    # once it falls, it passes within 3 cm of the point under the lamp (measured: 6 mm)
    from kilotwin.twin.scenario import LightConfig

    lamp = LightConfig(xy_m=(0.8, 1.3), height_m=0.3, reading=800.0)
    scenario = builtin("straight", 1, 1).replace(
        duration_s=150.0, lights=(lamp,), **_program(EXAMPLES / "move_to_light.c")
    )
    traj = run(scenario).trajectory
    d = np.hypot(traj["x_m"][:, 0] - 0.8, traj["y_m"][:, 0] - 1.3)
    assert d[0] == pytest.approx(0.5, abs=0.01) and d.min() < 0.03


DISPERSE = EXAMPLES / "disperse.c"


def _nearest_neighbour_m(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(T, n) each module's distance to its nearest neighbour at each sample."""
    dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
    d = np.sqrt(dx * dx + dy * dy)
    d[:, np.arange(x.shape[1]), np.arange(x.shape[1])] = np.inf
    return d.min(axis=2)


def test_disperse_spreads_a_free_swarm_and_no_two_bodies_overlap(tmp_path):
    from kilotwin.models.kilobot import KilobotParams
    from kilotwin.twin.scenario import LatticeConfig, StartConfig, SuccessConfig

    scenario = builtin("straight", 3, 3).replace(
        duration_s=120.0,
        lattice=LatticeConfig(3, 3, links="none"),
        start=StartConfig(com_xy_m=(1.0, 1.0), spacing_m=0.05),
        success=SuccessConfig(kind="none"),
        **_program(DISPERSE),
    )
    run(scenario, tmp_path / "run")
    with np.load(tmp_path / "run" / "trajectory.npz") as traj:
        nearest = _nearest_neighbour_m(traj["x_m"], traj["y_m"])
    assert nearest[0].mean() == pytest.approx(0.05, abs=1e-4)
    assert nearest[-1].mean() > 1.4 * nearest[0].mean()  # 5.0 -> 8.5 cm measured
    contact_m = KilobotParams().contact_distance_m
    assert nearest.min() > contact_m - 0.001  # they touch (4.0 cm), never pass through


ORBIT = EXAMPLES / "orbit.c"


def test_orbit_a_planet_circles_its_star_more_than_once(tmp_path):
    from kilotwin.twin.scenario import LatticeConfig, StartConfig, SuccessConfig

    scenario = builtin("straight", 2, 2).replace(
        duration_s=120.0,
        lattice=LatticeConfig(1, 2, links="none", first_id=0),  # the star is kilo_uid 0
        start=StartConfig(positions_m=((1.0, 1.0), (1.06, 1.0)), headings_deg=(0.0, 90.0)),
        success=SuccessConfig(kind="none"),
        **_program(ORBIT),
    )
    run(scenario, tmp_path / "run")
    with np.load(tmp_path / "run" / "trajectory.npz") as traj:
        x, y = traj["x_m"], traj["y_m"]
    dx, dy = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0]
    swept_deg = np.degrees(np.unwrap(np.arctan2(dy, dx)))  # analysis of the record only
    assert swept_deg[-1] - swept_deg[0] > 360.0  # counter-clockwise, 1.7 turns measured
    distance_m = np.sqrt(dx * dx + dy * dy)
    assert 0.05 < distance_m.min() and distance_m.max() < 0.075  # held near ORBIT_MM = 60
    assert x[-1, 0] == x[0, 0] and y[-1, 0] == y[0, 0]  # the star stands still


def test_a_fault_around_a_program_that_lights_on_messages_runs_its_course():
    """A program without a wake schedule, behind a fault, gets its messages at its ticks:
    until the fault starts, the trial is the one without the fault, to the bit (a fault
    that declared a schedule for it once had them handed over between ticks, and the
    program's LED change there stopped the trial)."""
    import dataclasses

    from kilotwin.twin.scenario import FaultConfig

    three = builtin("straight", 3, 3)  # uid 0 is the gradient's seed: its hops light LEDs
    lattice = dataclasses.replace(three.lattice, first_id=0)
    base = three.replace(duration_s=4.0, lattice=lattice, **_program(EXAMPLES / "gradient_hops.c"))
    late = run(base.replace(faults=(FaultConfig(module=9, after_s=100.0),)))
    plain = run(base)
    assert late.status == plain.status == "timeout"
    assert len(np.unique(plain.trajectory["led_rgb"][-1], axis=0)) > 1  # hop colours lit
    for key in ("x_m", "y_m", "heading_rad", "led_rgb"):
        np.testing.assert_array_equal(late.trajectory[key], plain.trajectory[key])
    stopped = run(base.replace(faults=(FaultConfig(module=9, after_s=1.0),)))
    assert stopped.status == "timeout"  # it ran on; module 9 stood still from 1 s
    t = stopped.trajectory["t_s"]
    x, y = stopped.trajectory["x_m"][:, 8], stopped.trajectory["y_m"][:, 8]
    moved_after = np.hypot(x[t > 1.5] - x[t > 1.5][0], y[t > 1.5] - y[t > 1.5][0]).max()
    assert moved_after < 0.01  # dragged a little by its springs at most
