"""Compile a Kilobot C program with the twin's kilolib into a shared object, cached.

The object is built at first use with the system C compiler (``$CC``, else ``cc``)
and kept in the user cache (``$KILOTWIN_CACHE``, else ``$XDG_CACHE_HOME/kilotwin``,
else ``~/.cache/kilotwin``) under the hash of everything that makes it: the
program's bytes, the headers of its own folder it includes (:func:`local_headers`),
kilolib's sources, the compiler and the flags.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from kilotwin.controllers.program_params import cflags_problems
from kilotwin.models.checks import ParameterError

C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")  # a macro name -DNAME may define
_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]*([<"])([^>"\n]+)[>"]', re.MULTILINE)
KILOLIB_SOURCES = (  # kt_guard.c: built on its own
    "kilolib.h",
    "debug.h",
    "kilombo.h",
    "avr/io.h",
    "avr/interrupt.h",
    "avr/pgmspace.h",
    "util/delay.h",
    "kilolib_twin.c",
)
# -fvisibility=hidden and -Bsymbolic: the program's names (main, setup, loop, its globals)
# bind inside its own object, never to the Python executable's or another module's copy.
BASE_FLAGS = (
    "-std=gnu11",
    "-O2",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-Wl,-Bsymbolic",
    "-Wall",
    "-ffp-contract=off",  # one rounding per operation, as Python does: no fused multiply-add
    "-fdiagnostics-color=never",
)

# The calls a program may not make on the process: linked with -Wl,--wrap=NAME, so that
# the program's calls to NAME land in kilolib_twin.c's __wrap_NAME (exit, a signal to
# itself, ... end that module's program, not the process; docs/kilolib.md).
WRAPPED = (
    "exit",
    "_exit",
    "_Exit",
    "quick_exit",
    "abort",
    "raise",
    "kill",
    "killpg",
    "sigqueue",
    "pthread_kill",
    "tgkill",
    "sigprocmask",
    "pthread_sigmask",
    "sigaction",
    "signal",
    "sysv_signal",
    "__sysv_signal",
    "bsd_signal",
    "sigset",
    "sigignore",
    "sighold",
    "sigblock",
    "sigsetmask",
    "alarm",
    "ualarm",
    "setitimer",
    "timer_create",
    "timer_settime",
    "timer_delete",
    "fork",
    "vfork",
    "sleep",
    "usleep",
    "nanosleep",
    "clock_nanosleep",
    "pause",
    "sigsuspend",
    "atexit",
    "at_quick_exit",
    "on_exit",
    "syscall",
    "printf",
    "__printf_chk",
    "vprintf",
    "puts",
    "putchar",
)
PROGRAM_FLAGS = ("-Wl," + ",".join(f"--wrap={name}" for name in WRAPPED),)
# --check-memory (`kilotwin run` sets it in a child process that preloads ASan's runtime):
# programs are built with AddressSanitizer and debug lines (docs/kilolib.md).
CHECK_MEMORY_ENV = "KILOTWIN_CHECK_MEMORY"
ASAN_FLAGS = ("-fsanitize=address", "-fno-omit-frame-pointer", "-g", "-O1")


def check_memory() -> bool:
    """Whether programs are built and loaded with AddressSanitizer in this process."""
    return os.environ.get(CHECK_MEMORY_ENV) == "1"


def asan_preload() -> list[str]:
    """The shared objects ``run --check-memory`` preloads: the compiler's AddressSanitizer
    runtime and its C++ runtime (which C++ extensions loaded later, matplotlib's among
    them, need ASan to find); ProgramBuildError when the compiler has no ASan runtime."""
    compiler = find_compiler()
    if compiler is None:
        raise ProgramBuildError("--check-memory: no C compiler found (set CC)", "--check-memory")
    found = []
    for name in ("libasan.so", "libstdc++.so"):
        done = subprocess.run(
            [compiler, f"-print-file-name={name}"], capture_output=True, text=True
        )
        path = done.stdout.strip()
        if done.returncode != 0 or not os.path.isabs(path) or not os.path.exists(path):
            raise ProgramBuildError(
                f"--check-memory: {Path(compiler).name} has no {name} (install the compiler's "
                "AddressSanitizer runtime, e.g. `apt install libasan8`)",
                "--check-memory",
            )
        found.append(os.path.realpath(path))
    return found


def asan_runtime_loaded() -> bool:
    """Whether AddressSanitizer's runtime is in this process (preloaded: it must come
    before any instrumented object is loaded)."""
    import ctypes

    return hasattr(ctypes.CDLL(None), "__asan_init")


class ProgramBuildError(ParameterError):
    """The program could not be built: no compiler, no file, or the compiler's errors."""

    def __init__(self, problem: str, program: str | Path):
        super().__init__([problem], f"program {str(program)!r}")


def kilolib_dir() -> Path:
    """The folder holding kilolib.h, debug.h and kilolib_twin.c (package data)."""
    return Path(str(resources.files("kilotwin.controllers") / "kilolib"))


def cache_dir() -> Path:
    """Where compiled programs are kept (created on demand)."""
    env = os.environ.get("KILOTWIN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "kilotwin"


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set, else ``cc`` on the PATH; None when there is none."""
    name = os.environ.get("CC", "cc")
    return shutil.which(name)


ProgramPath = str | Path | Sequence[str | Path]  # a .c file, a folder, or several .c files


def program_sources(program: ProgramPath) -> list[Path]:
    """The .c files a program is built from: the file itself, every ``*.c`` directly in a
    folder (sorted by name), or the files given, in their order.

    Raises :class:`ProgramBuildError` for a missing file or folder, a folder without a
    ``.c`` file, and a list whose files are not all in its first file's folder.
    """
    if isinstance(program, (str, Path)):
        src = Path(program)
        if src.is_dir():
            found = sorted(p for p in src.glob("*.c") if p.is_file())
            if not found:
                raise ProgramBuildError(
                    f"controller_params.program: the folder {str(src)!r} holds no .c file", src
                )
            return found
        if not src.is_file():
            raise ProgramBuildError(f"controller_params.program: no such file {str(src)!r}", src)
        return [src]
    files = [Path(f) for f in program]
    if not files:
        raise ProgramBuildError("controller_params.program: an empty list of files", "[]")
    root = files[0].resolve().parent
    for k, f in enumerate(files):
        if not f.is_file():
            raise ProgramBuildError(f"controller_params.program[{k}]: no such file {str(f)!r}", f)
        if f.resolve().parent != root:
            raise ProgramBuildError(
                f"controller_params.program[{k}]: {str(f)!r} is not in the first file's "
                f"folder {str(root)!r}: a program's .c files share one folder",
                f,
            )
    return files


def program_root(program: ProgramPath) -> Path:
    """The program's own folder: the folder given, or the (first) file's folder."""
    if isinstance(program, (str, Path)) and Path(program).is_dir():
        return Path(program).resolve()
    first = program if isinstance(program, (str, Path)) else next(iter(program))
    return Path(first).resolve().parent


def program_label(program: ProgramPath) -> str:
    """The program as messages name it: its path, or its files joined by spaces."""
    if isinstance(program, (str, Path)):
        return str(program)
    return " ".join(str(f) for f in program)


def build_program(program: ProgramPath, extra_flags: Sequence[str] = ()) -> Path:
    """The compiled shared object of ``program`` with kilolib (built now unless cached):
    one .c file, a folder (every .c file in it) or several .c files of one folder.

    Raises :class:`ProgramBuildError` naming the problem: no such file, no compiler,
    or the compiler's own messages (file and line) when the program does not compile.
    """
    label = program_label(program)
    bad = cflags_problems(extra_flags)
    if bad:
        raise ParameterError(bad, f"program {label!r}")
    sources = program_sources(program)
    lib = kilolib_dir()
    asan: tuple[str, ...] = ()
    if check_memory():
        if not asan_runtime_loaded():
            raise ProgramBuildError(
                f"{CHECK_MEMORY_ENV}=1 but AddressSanitizer's runtime is not loaded in this "
                "process: use `kilotwin run --check-memory` (docs/kilolib.md)",
                label,
            )
        asan = ASAN_FLAGS
    # every name resolved at link time: a function of a .c file left out is the linker's
    # "undefined reference" with its file and line, not a failed load later
    defs = () if asan else ("-Wl,-z,defs",)
    name = sources[0].stem if len(sources) == 1 else program_root(program).name or "program"
    return build_shared(
        name,
        [*sources, lib / "kilolib_twin.c"],
        [program_root(program), lib],
        [*[lib / f for f in KILOLIB_SOURCES if f.endswith(".h")], *local_headers(program)],
        [*BASE_FLAGS, *PROGRAM_FLAGS, *defs, *asan, *extra_flags],
        label=label,
    )


def local_headers(program: ProgramPath) -> list[Path]:
    """The files the program includes from its own folder, directly or through each other.

    Found as the compiler does (``"x.h"``: the including file's folder, then the program's;
    ``<x.h>``: the program's), so that they key the build's cache and travel with the
    program. An ``#include`` in a comment or an inactive ``#if`` counts too (a rebuild,
    never a stale object); a macro-named ``#include NAME`` is not followed. For a program
    of several .c files, those of all of them (the .c files themselves not included).
    """
    sources = [p.resolve() for p in program_sources(program)]
    root = program_root(program)
    found: list[Path] = []
    todo, seen = list(sources), set(sources)
    while todo:
        current = todo.pop(0)
        for quote, name in _INCLUDE.findall(current.read_text(errors="replace")):
            for folder in [current.parent, root] if quote == '"' else [root]:
                path = (folder / name.strip()).resolve()
                if path.is_file():
                    if path not in seen:
                        seen.add(path)
                        found.append(path)
                        todo.append(path)
                    break
    return found


def build_shared(
    name: str,
    sources: Sequence[Path],
    include_dirs: Sequence[Path],
    headers: Sequence[Path],
    flags: Sequence[str],
    label: str | Path,
) -> Path:
    """``sources`` compiled into one shared object in the cache, keyed by every input's hash."""
    compiler = find_compiler()
    if compiler is None:
        raise ProgramBuildError(
            f"no C compiler found (looked for {os.environ.get('CC', 'cc')!r} on the PATH; "
            "set CC or install one, e.g. `apt install gcc`); Python controllers need none",
            label,
        )
    digest = hashlib.sha256()
    for part in [Path(f).read_bytes() for f in (*sources, *headers)]:
        digest.update(len(part).to_bytes(8, "little") + part)
    digest.update("\0".join([compiler, *flags]).encode())
    out_dir = cache_dir() / "programs"
    target = out_dir / f"{name}-{digest.hexdigest()[:20]}.so"
    if target.is_file():
        return target
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(f".{os.getpid()}.tmp")
    cmd = [
        compiler,
        *flags,
        *[f"-I{d}" for d in include_dirs],
        *[str(f) for f in sources],
        "-o",
        str(tmp),
        "-lm",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        tmp.unlink(missing_ok=True)
        messages = (done.stderr or done.stdout).strip()
        raise ProgramBuildError(
            f"does not compile ({Path(compiler).name} exit {done.returncode}):\n{messages}", label
        )
    os.replace(tmp, target)  # atomic: a concurrent build finds a whole file or none
    return target


def program_macros(program: ProgramPath, extra_flags: Sequence[str] = ()) -> dict[str, str]:
    """Every object-like macro defined at the end of preprocessing ``program`` as it is
    built (kilolib's include path, ``extra_flags``): ``cc -E -dM``, name -> value text.

    Shows what a ``-DNAME=value`` became: the program may redefine or ``#undef`` it. For
    a program of several .c files, a name one of them ends with another value wins (the
    value the files disagree with the given one on is the one reported).
    """
    label = program_label(program)
    sources = program_sources(program)
    compiler = find_compiler()
    if compiler is None:
        raise ProgramBuildError("no C compiler found (set CC or install one)", label)
    given = dict(_flag_macro(f) for f in extra_flags if f.startswith("-D"))
    macros: dict[str, str] = {}
    for src in sources:
        cmd = [compiler, "-std=gnu11", "-E", "-dM", *extra_flags]
        cmd += [f"-I{program_root(program)}", f"-I{kilolib_dir()}", str(src)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            messages = (done.stderr or done.stdout).strip()
            raise ProgramBuildError(
                f"does not preprocess ({Path(compiler).name} exit {done.returncode}):\n{messages}",
                label,
            )
        for line in done.stdout.splitlines():
            _, name, value = (line.split(None, 2) + ["", "", ""])[:3]
            if line.startswith("#define ") and "(" not in name:
                if name not in macros or macros[name] == given.get(name):
                    macros[name] = value.strip()
    return macros


def _flag_macro(flag: str) -> tuple[str, str]:
    """(NAME, value) of a ``-DNAME[=value]`` flag (``1`` without a value, as cc has it)."""
    name, eq, value = flag[2:].partition("=")
    return name, value.strip() if eq else "1"
