"""Progress bars on stderr (tqdm), counting unsuccessful items apart from those that raised."""

from __future__ import annotations

import sys
from typing import TextIO


def is_terminal(stream: TextIO) -> bool:
    """Whether ``stream`` is a terminal (False for a pipe, a file, a closed stream)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """``total`` items on a tqdm bar; ``done`` counts each, and the bar's postfix shows
    how many were unsuccessful (ran, did not succeed) and how many raised (crashed)."""

    def __init__(
        self,
        total: float,
        label: str,
        stream: TextIO | None = None,
        enabled: bool = True,
        unit: str = "trial",
        tty_only: bool = False,
    ):
        """``tty_only``: no bar at all unless ``stream`` is a terminal (``run``'s bar over
        simulated seconds; a study's bar also writes a line to a log every 10 s)."""
        from tqdm import tqdm

        stream = stream or sys.stderr
        tty = is_terminal(stream)
        enabled = enabled and (tty or not tty_only)
        self.enabled = enabled
        self.unsuccessful = 0
        self.raised = 0
        self._bar = tqdm(
            total=total,
            desc=label,
            unit=unit,
            file=stream,
            disable=not enabled,
            mininterval=0.2 if tty else 10.0,  # a log file gets a line every 10 s
            dynamic_ncols=tty,
            leave=True,
        )

    def done(self, success: bool = True, raised: bool = False) -> None:
        """One item finished: successful, unsuccessful, or raised (it has no result)."""
        self.raised += int(raised)
        self.unsuccessful += int(not raised and not success)
        self._bar.set_postfix_str(
            f"unsuccessful {self.unsuccessful}, raised {self.raised}", refresh=False
        )
        self._bar.update(1)

    def advance_to(self, value: float) -> None:
        """Move the bar to ``value`` of ``total`` (a simulated time)."""
        if value > self._bar.n:
            self._bar.update(value - self._bar.n)

    def close(self) -> None:
        self._bar.close()
