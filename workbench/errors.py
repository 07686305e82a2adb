"""The one exception root of the workbench and its subclasses.

Every error a user can cause derives from :class:`WorkbenchError`; the CLI prints
``str(error)`` as one line and exits with status 2. Each subclass carries the data
that locates the problem so a message can say what to fix.
"""

from __future__ import annotations


class WorkbenchError(Exception):
    """Root of all errors caused by input (files, values, infeasible requests)."""


class ProblemError(WorkbenchError):
    """A problem file is missing, malformed, or holds a bad value.

    ``file``: path of the file; ``key``: dotted key path (``manipulability.positions[2]``);
    ``expected``: what the key should hold; ``got``: what was found (optional).
    """

    def __init__(self, file: str, key: str, expected: str, got: str | None = None, message: str | None = None) -> None:
        self.file, self.key, self.expected, self.got = file, key, expected, got
        where = f"{file}: {key}" if key else file
        if message is not None:  # a finding that is not a type error ("radius cannot join ...")
            msg = f"{where}: {message}"
        else:
            msg = f"{where}: expected {expected}"
            if got is not None:
                msg += f", got {got}"
        super().__init__(msg)


class UnreachableError(WorkbenchError):
    """A task-space point lies outside the robot's workspace."""

    def __init__(self, point: str, reach: str) -> None:
        self.point, self.reach = point, reach
        super().__init__(f"{point} is out of reach: {reach}")


class SolverError(WorkbenchError):
    """A numerical solver failed (infeasible QP, NLP that did not converge, ...)."""

    def __init__(self, stage: str, status: str, hint: str = "") -> None:
        self.stage, self.status = stage, status
        super().__init__(f"{stage}: solver failed ({status})" + (f"; {hint}" if hint else ""))
