"""The one exception root of the workbench and its subclasses.

Every error a user can cause derives from :class:`WorkbenchError`; the CLI prints
``str(error)`` as one line, ``FILE: KEY: MESSAGE``, and exits with status 2. Library code
raises with the ``key`` it knows (``"ik.q0"``, ``"K"``) and no file; whoever knows more
adds it: a stage's :meth:`~workbench.problem.Table.located` prefixes the table's key and
file, :func:`workbench.solve.solve` adds the problem file to what is still unlocated.
"""

from __future__ import annotations

import re

_BREAKS = re.compile(r"\s*[\r\n\v\f\x1c-\x1e\x85\u2028\u2029]+\s*")


def one_line(text: str, breaks: str | None = None) -> str:
    """``text`` with newlines and other control characters escaped (``\\n``, ``\\x00``): an
    error is one line even when a key, a path or a solver's message holds a newline.
    ``breaks``: what a line break (with the blanks about it) becomes instead, for the lines
    of a library's text quoted in a message (toppra's, pinocchio's, casadi's): ``"; "``
    reads as one sentence."""
    text = str(text)
    if breaks is not None:
        text = _BREAKS.sub(breaks, text.strip())
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class WorkbenchError(Exception):
    """Root of all errors caused by input (files, values, infeasible requests).

    ``message``: what is wrong and what to do; ``key``: the dotted key of the problem file
    it concerns (or a stage name), if any; ``file``: the problem file, once known.
    ``str(error)`` is one line, ``FILE: KEY: MESSAGE``, whatever the parts hold (control
    characters escaped, so that a path with a newline is told apart; a library's text is
    joined with :func:`one_line` ``(text, "; ")`` where it is quoted): a Python caller gets
    the line the CLI prints.
    """

    def __init__(self, message: str, key: str | None = None, file: str | None = None) -> None:
        message = one_line(message)
        self.message, self.key, self.file = message, key, file
        super().__init__(message)

    def __str__(self) -> str:
        return one_line(": ".join(str(part) for part in (self.file, self.key, self.message) if part))

    def located(self, file: str, prefix: str | None = None) -> WorkbenchError:
        """This error, given ``file`` and its key put under ``prefix``, unless it names a file already."""
        if self.file is None:
            self.file = str(file)
            if prefix:
                self.key = f"{prefix}.{self.key}" if self.key else prefix
        return self


class ProblemError(WorkbenchError):
    """A problem file is missing, malformed, or holds a bad value.

    ``file``: path of the file; ``key``: dotted key path (``manipulability.positions[2]``);
    ``expected``: what the key should hold; ``got``: what was found (optional);
    ``message``: a finding that is not a type error (replaces "expected ...").
    """

    def __init__(self, file: str, key: str, expected: str, got: str | None = None, message: str | None = None) -> None:
        self.expected, self.got = expected, got
        if message is None:
            message = f"expected {expected}" + (f", got {got}" if got is not None else "")
        super().__init__(message, key or None, file)


class UnreachableError(WorkbenchError):
    """A task-space point lies outside the robot's workspace."""

    def __init__(self, point: str, reach: str, key: str | None = None) -> None:
        self.point, self.reach = point, reach
        super().__init__(f"{point} is out of reach: {reach}", key)


class SolverError(WorkbenchError):
    """A numerical solver failed (infeasible QP, NLP that did not converge, ...).

    ``stage``: the key of the stage or table whose solver failed; ``status``: the solver's.
    """

    partial = None  # what the solver made before it failed, where it can say (a diverged CLIK's result)

    def __init__(self, stage: str, status: str, hint: str = "") -> None:
        self.stage, self.status = stage, status
        super().__init__(f"solver failed ({status})" + (f"; {hint}" if hint else ""), stage)
