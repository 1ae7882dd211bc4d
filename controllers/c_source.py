"""A Kilobot C program's source as it travels: its text and its own folder's headers.

What ``reproduce``'s workers, a ``tune`` study and an FMU receive instead of a path
(they may run where the user's file is not), written back to a folder for each build
(controllers/c_build.py keys the build on the same headers), and the checks that a
``--define`` name reaches it.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from kilotwin.controllers.c_build import (
    ProgramBuildError,
    ProgramPath,
    local_headers,
    program_label,
    program_macros,
    program_root,
    program_sources,
)

DEFINE_NEEDS_PROGRAM = (
    "--define: builds a C program; give --program FILE.c (or a scenario whose "
    "controller is 'program'), not controller {!r}"
)


@dataclass(frozen=True)
class ProgramSource:
    """A C program by the path it was given as (reports, commands), its text and the
    headers of its folder it includes, (path relative to that folder, text).

    A program of several .c files (a folder, or a list of files of one folder) has no
    ``text`` of its own: its .c files travel among ``headers``, each by its path in the
    folder, and :meth:`write_to` gives back the folder, which builds as they did.
    ``files`` is the program as it was given, one path per ``--program``: the .c file,
    the folder, or each .c file of a list (``path`` joins those with spaces, so a path
    with a space cannot be split back from it).
    """

    path: str
    text: str = field(repr=False)
    headers: tuple[tuple[str, str], ...] = field(default=(), repr=False)
    files: tuple[str, ...] = ()

    @classmethod
    def read(cls, path: ProgramPath) -> ProgramSource:
        """The program and its :func:`~kilotwin.controllers.c_build.local_headers`; a
        header outside the program's folder is refused (it would not travel)."""
        sources = program_sources(path)
        root = program_root(path)
        files = local_headers(path)
        single = isinstance(path, (str, Path)) and not Path(path).is_dir()
        if not single:
            files = [*(f.resolve() for f in sources), *files]
        headers = []
        label = program_label(path)
        for header in files:
            if not header.is_relative_to(root):
                raise ProgramBuildError(
                    f"includes {str(header)!r}, outside the program's folder {str(root)!r}: "
                    "only the program's folder travels with it (copy the header beside it)",
                    label,
                )
            headers.append((header.relative_to(root).as_posix(), header.read_text()))
        text = sources[0].read_text() if single else ""
        given = (path,) if isinstance(path, (str, Path)) else tuple(path)
        return cls(label, text, tuple(headers), tuple(str(f) for f in given))

    @property
    def several_files(self) -> bool:
        """Whether the program is built from several .c files (a folder, a list)."""
        return not self.text and any(name.endswith(".c") for name, _ in self.headers)

    @property
    def sha256(self) -> str:
        """16 hex digits of the program and its headers (of the text alone when it has
        none, as before headers travelled: older study and results folders keep theirs)."""
        digest = hashlib.sha256(self.text.encode())
        for relative, text in self.headers:
            digest.update(f"\0{relative}\0{len(text)}\0{text}".encode())
        return digest.hexdigest()[:16]

    @property
    def texts(self) -> list[str]:
        """The program's text and its headers' (where a constant may be used)."""
        return [self.text, *(text for _, text in self.headers)]

    def write_to(self, folder: str | Path, name: str | None = None) -> Path:
        """The program written as ``folder/name`` (default: its own file name), its
        headers beside it as they were; the program's path (the folder itself for a
        program of several .c files: ``name`` is not used)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for relative, text in self.headers:
            (folder / relative).parent.mkdir(parents=True, exist_ok=True)
            (folder / relative).write_text(text)
        if self.several_files:
            return folder
        path = folder / (name or Path(self.path).name)
        path.write_text(self.text)
        return path

    @contextlib.contextmanager
    def materialised(self) -> Iterator[str]:
        """The program written to a fresh folder (:meth:`write_to`) for one build."""
        with owned_tempdir("kilotwin-program-") as folder:
            yield str(self.write_to(folder))


_OWNED = re.compile(r"kilotwin-[a-z]+-(\d+)-")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_orphaned_tempdirs(wait_s: float = 0.0) -> list[Path]:
    """Remove this user's ``kilotwin-KIND-PID-*`` temporary folders whose process is gone
    (killed, e.g. by kill -9, before it could remove them); the folders removed.

    ``wait_s`` > 0: a folder whose process still runs is watched that long, and removed if
    the process ends first (a killed batch's workers outlive their client for a moment);
    a live process's own folder goes away by itself within milliseconds.
    """
    removed: list[Path] = []
    waiting = _scan_owned(removed)
    deadline = time.monotonic() + wait_s
    while waiting and time.monotonic() < deadline:
        time.sleep(_ORPHAN_POLL_S)
        waiting = [
            (path, pid)
            for path, pid in waiting
            if os.path.isdir(path) and not _gone(path, pid, removed)
        ]
    return removed


_ORPHAN_POLL_S = 0.05


def _gone(path: str, pid: int, removed: list[Path]) -> bool:
    """Remove ``path`` if its process ``pid`` has ended (then True)."""
    if _pid_alive(pid):
        return False
    shutil.rmtree(path, ignore_errors=True)
    removed.append(Path(path))
    return True


def _scan_owned(removed: list[Path]) -> list[tuple[str, int]]:
    """One pass over the temporary folder: the orphans removed (into ``removed``), and
    (path, pid) of the folders whose process still runs."""
    root = Path(tempfile.gettempdir())
    try:
        entries = list(os.scandir(root))
    except OSError:
        return []
    alive = []
    for entry in entries:
        match = _OWNED.match(entry.name)
        if match is None or int(match.group(1)) == os.getpid():
            continue
        try:
            if entry.stat(follow_symlinks=False).st_uid != os.getuid() or not entry.is_dir():
                continue
        except OSError:
            continue
        pid = int(match.group(1))
        if not _gone(entry.path, pid, removed):
            alive.append((entry.path, pid))
    return alive


@functools.cache
def _remove_orphans_once(pid: int) -> None:
    """:func:`remove_orphaned_tempdirs`, once per process (keyed by pid: a forked worker
    scans again)."""
    remove_orphaned_tempdirs()


@contextlib.contextmanager
def owned_tempdir(prefix: str) -> Iterator[str]:
    """A temporary folder named ``PREFIX<pid>-...``, removed at the end; a process killed
    inside leaves it to the next process's :func:`remove_orphaned_tempdirs` (its pid gone),
    which scans the temporary folder once per process, not once per build."""
    _remove_orphans_once(os.getpid())
    with tempfile.TemporaryDirectory(prefix=f"{prefix}{os.getpid()}-") as folder:
        yield folder


def unmentioned_defines(names: Sequence[str], program: ProgramSource) -> list[str]:
    """A problem for each ``--define`` name that the program and its headers never
    mention: a misspelt name would change nothing."""
    return [
        f"--define {name}: {program.path} never mentions {name} (misspelt?)"
        for name in names
        if not any(re.search(rf"\b{re.escape(name)}\b", text) for text in program.texts)
    ]


def ineffective_defines(program: ProgramPath, defines: Sequence[tuple[str, str]]) -> list[str]:
    """A problem for each ``--define NAME=VALUE`` whose value the build would not see: the
    program's own unguarded ``#define NAME`` (or an ``#undef``) replaces it, read back from
    the preprocessor (``cc -E -dM``) with every define given. None when the program does
    not preprocess (its build says why)."""
    flags = [f"-D{name}={value}" for name, value in defines]
    try:
        macros = program_macros(program, flags)
    except ProgramBuildError:
        return []
    return [
        f"--define {name}: {program_label(program)} ends with {name} = "
        f"{macros.get(name, '(undefined)')!r}, not the {str(value).strip()!r} given (its "
        f"own #define wins): guard it with #ifndef {name} ... #endif"
        for name, value in defines
        if macros.get(name) != str(value).strip()
    ]
