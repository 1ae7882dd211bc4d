"""A small progress bar on stderr: a redrawn bar in a terminal, sparse lines otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Counts done items of ``total`` with failures and an ETA."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None, enabled: bool = True):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.done = 0
        self.failures = 0
        self._start = time.monotonic()
        self._last_line = -1.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, done: int | None = None, failed: bool = False) -> None:
        self.done = self.done + 1 if done is None else done
        self.failures += int(failed)
        if not self.enabled:
            return
        elapsed = time.monotonic() - self._start
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        frac = self.done / self.total
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        text = (
            f"{self.label} [{bar}] {self.done}/{self.total} failures {self.failures} "
            f"elapsed {elapsed:5.0f}s eta {eta:5.0f}s"
        )
        if self._tty:
            self.stream.write("\r" + text + ("\n" if self.done >= self.total else ""))
            self.stream.flush()
        elif self.done >= self.total or elapsed - self._last_line >= 10.0:
            self._last_line = elapsed
            self.stream.write(text + "\n")
            self.stream.flush()
