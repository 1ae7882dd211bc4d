"""The progress bar counts unsuccessful items apart from those that raised."""

import io

from kilotwin.twin.progress import Progress, is_terminal


class FakeTerminal(io.StringIO):
    """A stream that says it is a terminal (as stderr is in an interactive shell)."""

    def isatty(self) -> bool:
        return True


def test_unsuccessful_and_raised_are_counted_apart():
    stream = io.StringIO()
    bar = Progress(4, "straight", stream=stream)
    bar.done(success=True)
    bar.done(success=False)
    bar.done(raised=True)
    bar.done(success=False)
    bar.close()
    assert (bar.unsuccessful, bar.raised) == (2, 1)
    last = stream.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert "4/4" in last and "unsuccessful 2, raised 1" in last and last.startswith("straight")


def test_a_disabled_bar_writes_nothing_and_a_time_bar_advances_to_its_total():
    stream = io.StringIO()
    bar = Progress(10, "quiet", stream=stream, enabled=False)
    bar.done()
    bar.close()
    assert stream.getvalue() == ""
    stream = io.StringIO()
    bar = Progress(800, "run 3x3", stream=stream, unit="s")
    for t in (100, 50, 800):  # never backwards
        bar.advance_to(t)
    bar.close()
    assert "800/800" in stream.getvalue().replace("\r", "\n").strip().splitlines()[-1]


def test_a_terminal_only_bar_shows_on_a_terminal_and_nowhere_else():
    tty, pipe = FakeTerminal(), io.StringIO()
    for stream in (tty, pipe):
        bar = Progress(30, "straight 2x2", stream=stream, unit="s", tty_only=True)
        bar.advance_to(12)
        bar.advance_to(30)
        bar.close()
    assert is_terminal(tty) and not is_terminal(pipe)
    last = tty.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith("straight 2x2") and "30/30" in last and "s/s" in last
    assert pipe.getvalue() == ""  # a pipe or a log: nothing at all
    closed = io.StringIO()
    closed.close()
    assert not is_terminal(closed)  # a closed stream is no terminal, and no error
