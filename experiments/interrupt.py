"""The interruption of a resumable workflow, saying what it kept."""

from __future__ import annotations


class Interrupted(KeyboardInterrupt):
    """A workflow stopped by Ctrl-C (or SIGINT); ``kept`` says what its folder or study holds
    (every finished trial stays: call it again with the same settings to continue)."""

    def __init__(self, kept: str):
        super().__init__(kept)
        self.kept = kept
