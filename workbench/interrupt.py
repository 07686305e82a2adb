"""Ctrl-C and SIGTERM end a run with nothing written, even inside a solver.

CasADi polls Python's signal handlers while IPOPT iterates and turns a KeyboardInterrupt
into a failed solve ("User_Requested_Stop", or an exception of its own), which a stage
would report as an infeasible problem, or the interrupt is consumed and the run goes on.
The handlers below record the signal first, so :func:`check` can raise it again wherever
the solve passes (each stage, before the result folder is renamed into place) and the
command maps it to exit status 130 (Ctrl-C) or 143 (SIGTERM).
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_received: int | None = None
_deferred = False  # inside deferred(): a signal is recorded, and raised when the block ends
_written: Path | None = None


class Terminated(BaseException):
    """SIGTERM: unwinds like KeyboardInterrupt, so every ``finally`` cleans up."""


def _handler(signum, frame) -> None:
    global _received
    _received = signum
    if _deferred:
        return
    raise KeyboardInterrupt if signum == signal.SIGINT else Terminated


def install() -> dict:
    """Route SIGINT and SIGTERM through the recording handler (the command does this);
    returns the handlers it replaced, for :func:`restore`."""
    global _received, _written
    _received = _written = None
    return {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}


def restore(previous: dict) -> None:
    """Put back the handlers :func:`install` replaced."""
    for s, h in previous.items():
        signal.signal(s, h)


def received() -> int | None:
    """The signal that asked the run to stop, if one did."""
    return _received


def check() -> None:
    """Raise the recorded signal again: a solver that swallowed it does not end the run."""
    if _received == signal.SIGINT:
        raise KeyboardInterrupt
    if _received is not None:
        raise Terminated


@contextmanager
def deferred() -> Iterator[None]:
    """A block no signal cuts in two (a folder's replacement): a signal that arrives inside
    is raised when the block has ended."""
    global _deferred
    _deferred = True
    try:
        yield
    finally:
        _deferred = False
    check()


def wrote(path: Path) -> None:
    """Record that ``path`` is in place: an interrupt after this says so, not "nothing written"."""
    global _written
    _written = path


def written() -> Path | None:
    """The folder a run put in place before it was interrupted, if any."""
    return _written
