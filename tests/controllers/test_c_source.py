"""A C program's source as it travels: read with its folder's headers, written back,
fingerprinted, and the --define names it mentions."""

import hashlib
import os

import pytest

from kilotwin.controllers.c_build import ProgramBuildError, local_headers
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
