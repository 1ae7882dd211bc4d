"""A C program's source as it travels: read with its folder's headers, written back,
fingerprinted, and the --define names it mentions."""

import hashlib
import os
import threading

import pytest

from kilotwin.controllers.c_build import ProgramBuildError, find_compiler, local_headers
from kilotwin.controllers.c_source import ProgramSource, unmentioned_defines

PROGRAM = '#include "speed.h"\n#include "lib/turn.h"\nint main(void){return SPEED;}\n'


@pytest.fixture
def program(tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "speed.h").write_text("#define SPEED 40\n")
    (tmp_path / "lib" / "turn.h").write_text("#define TURN_MS 500\n")
    (tmp_path / "prog.c").write_text(PROGRAM)
    return tmp_path / "prog.c"


def test_written_back_it_reads_the_same(program, tmp_path):
    source = ProgramSource.read(program)
    assert source.headers == (
        ("speed.h", "#define SPEED 40\n"),
        ("lib/turn.h", "#define TURN_MS 500\n"),
    )
    copy = source.write_to(tmp_path / "elsewhere")
    assert copy == tmp_path / "elsewhere" / "prog.c"
    again = ProgramSource.read(copy)
    assert (again.text, again.headers, again.sha256) == (source.text, source.headers, source.sha256)
    with source.materialised() as path:
        assert ProgramSource.read(path).headers == source.headers


def test_the_fingerprint_is_the_texts_alone_without_headers_and_follows_each_header(program):
    bare = ProgramSource("p.c", PROGRAM)
    assert bare.sha256 == hashlib.sha256(PROGRAM.encode()).hexdigest()[:16]  # as before
    source = ProgramSource.read(program)
    (program.parent / "lib" / "turn.h").write_text("#define TURN_MS 501\n")
    assert len({bare.sha256, source.sha256, ProgramSource.read(program).sha256}) == 3


def test_a_header_outside_the_programs_folder_cannot_travel(tmp_path):
    (tmp_path / "common.h").write_text("#define X 1\n")
    (tmp_path / "prog").mkdir()
    path = tmp_path / "prog" / "prog.c"
    path.write_text('#include "../common.h"\nint main(void){return 0;}\n')
    assert local_headers(path) == [(tmp_path / "common.h").resolve()]  # keys the cache
    with pytest.raises(ProgramBuildError, match="outside the program's folder"):
        ProgramSource.read(path)


def test_a_define_is_mentioned_in_the_program_or_a_header(program):
    source = ProgramSource.read(program)
    found = unmentioned_defines(["SPEED", "TURN_MS", "TURN", "SPEEDY"], source)
    assert found == [
        f"--define TURN: {program} never mentions TURN (misspelt?)",
        f"--define SPEEDY: {program} never mentions SPEEDY (misspelt?)",
    ]


def test_a_killed_processs_temporary_folder_is_removed_and_a_live_ones_kept(tmp_path, monkeypatch):
    import subprocess
    import sys

    from kilotwin.controllers import c_source

    monkeypatch.setattr(c_source.tempfile, "tempdir", str(tmp_path))
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead = tmp_path / f"kilotwin-program-{int(done.stdout)}-abc"  # that process has ended
    live = tmp_path / f"kilotwin-program-{os.getppid()}-abc"
    for folder in (dead, live):
        folder.mkdir()
    assert c_source.remove_orphaned_tempdirs() == [dead]
    assert not dead.exists() and live.exists()


# a program of two .c files (main.c calls drive() of drive.c), in a folder named with a space
SPLIT = {
    "main.c": '#include <kilolib.h>\n#include "drive.h"\n'
    "void setup(void) { spinup_motors(); drive(); }\nvoid loop(void) {}\n"
    "int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }\n",
    "drive.c": '#include <kilolib.h>\n#include "drive.h"\n'
    "void drive(void) { set_motors(kilo_straight_left, kilo_straight_right); }\n",
    "drive.h": "void drive(void);\n",
}


@pytest.fixture
def split(tmp_path):
    folder = tmp_path / "my program"
    folder.mkdir()
    for name, text in SPLIT.items():
        (folder / name).write_text(text)
    return folder


def test_files_are_the_paths_as_given_one_per_program_option(split, program):
    files = [str(split / "main.c"), str(split / "drive.c")]
    source = ProgramSource.read(files)
    assert source.files == tuple(files) and source.several_files
    assert source.path == " ".join(files)  # the label: no way back where a path has a space
    assert ProgramSource.read(split).files == (str(split),)
    assert ProgramSource.read(program).files == (str(program),)
    assert ProgramSource("p.c", PROGRAM).files == ()  # made by hand: named by its path


@pytest.mark.slow
def test_reproduces_printed_command_reruns_a_program_whose_path_has_a_space(split, tmp_path):
    import json
    import shlex

    from kilotwin import cli

    if find_compiler() is None:
        pytest.skip("needs a C compiler (cc)")
    argv = ["reproduce", "straight", "--sizes", "1", "--trials", "1", "--duration", "2"]
    argv += ["--quiet", "--workers", "0"]
    argv += ["--program", str(split / "main.c"), "--program", str(split / "drive.c")]
    assert cli.main([*argv, "--out", str(tmp_path / "first")]) == 0
    report = (tmp_path / "first" / "report.md").read_text()
    command = next(line for line in report.splitlines() if line.startswith("kilotwin reproduce"))
    again = shlex.split(command)
    assert again[again.index("--out") + 1] == str(tmp_path / "first")
    again[again.index("--out") + 1] = str(tmp_path / "again")
    assert [again[k + 1] for k, a in enumerate(again) if a == "--program"] == argv[-3::2]
    assert cli.main([*again[1:], "--quiet"]) == 0

    def record(out):
        return json.loads((out / "trials" / "straight-1x1-000.json").read_text())

    first, rerun = record(tmp_path / "first"), record(tmp_path / "again")
    assert rerun["speed_m_s"] == first["speed_m_s"] > 0.005  # it drove, the same


def test_an_orphan_whose_process_ends_soon_is_removed_when_waited_for(tmp_path, monkeypatch):
    # a killed batch's worker outlives its client for a moment: waited for, its folder goes
    import subprocess
    import sys
    import time

    from kilotwin.controllers import c_source

    monkeypatch.setattr(c_source.tempfile, "tempdir", str(tmp_path))
    dying = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.4)"])
    folder = tmp_path / f"kilotwin-program-{dying.pid}-abc"
    folder.mkdir()
    assert c_source.remove_orphaned_tempdirs() == [] and folder.exists()  # not waited for
    threading.Thread(target=dying.wait, daemon=True).start()  # reaped once it ends
    start = time.monotonic()
    assert c_source.remove_orphaned_tempdirs(wait_s=10.0) == [folder]
    assert not folder.exists()
    assert time.monotonic() - start < 5.0  # it stopped waiting once the folder was done
