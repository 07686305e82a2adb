"""Progress of a solve on stderr: a bar redrawn in place on a terminal, plain lines otherwise.

Stages report with one-line messages; a message ``"WHAT k/N: DETAIL"`` is a step of a
counted job (the plots) and becomes a bar on a terminal. Logs and pipes get every message
as a line of its own, so nothing is lost where no terminal redraws it.
"""

from __future__ import annotations

import re
import sys
from typing import TextIO

from .errors import one_line

COUNTED = re.compile(r"(?P<what>.+?) (?P<k>\d+)/(?P<n>\d+): (?P<detail>.*)")
WIDTH = 24  # characters of the bar


class Progress:
    """``progress(message)``: what a solve calls with each step."""

    def __init__(self, stream: TextIO | None = None, terminal: bool | None = None):
        self.stream = stream or sys.stderr
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self.open = False  # a bar is drawn and its line not ended

    def __call__(self, message: str) -> None:
        message = one_line(message)
        counted = COUNTED.fullmatch(message) if self.terminal else None
        if counted is None:
            self._end_bar()
            print(f"workbench: {message}", file=self.stream, flush=True)
            return
        k, n = int(counted["k"]), int(counted["n"])
        filled = WIDTH * k // max(n, 1)
        bar = "#" * filled + "-" * (WIDTH - filled)
        self.stream.write(f"\r\x1b[Kworkbench: {counted['what']} [{bar}] {k}/{n} {counted['detail']}")
        self.stream.flush()
        self.open = k < n
        if not self.open:
            self.stream.write("\n")
            self.stream.flush()

    def _end_bar(self) -> None:
        if self.open:
            self.stream.write("\n")
            self.open = False
