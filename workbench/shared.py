"""Work shared with one forked child process: the plots of a result (matplotlib draws on one
core) and the problems of a ``workbench solve`` of several. Each process claims the next job
from a shared counter when it is free, so a few long jobs do not leave one idle. The child
sends what it says and what it finished through a pipe; the parent reports both, in the
order they come, and raises the child's failure (a user's error, a full disk) as its own."""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator

from . import interrupt
from .errors import WorkbenchError, one_line

Job = Callable[[Callable[[str], None]], str]  # (say) -> the name of what it made

DONE, SAID, FAILED = b"D", b"S", b"F"  # the first byte of a line from the child
_busy: list[bool] = []  # this process shares work already: a job's own work runs in it alone


def share(jobs: list[Job], done: Callable[[str], None], say: Callable[[str], None] = lambda line: None) -> None:
    """Run ``jobs`` here and, where the machine has two cores or more, in a forked child:
    ``done(name)`` for each finished one (the child's too), ``say(line)`` for each line a
    job says. A job that shares work itself runs it in its own process (no fork in a fork)."""
    if len(jobs) < 2 or (os.cpu_count() or 1) < 2 or not hasattr(os, "fork") or _busy:
        for job in jobs:
            done(job(say))
        return
    import multiprocessing

    counter = multiprocessing.get_context("fork").Value("i", 0)

    def claimed() -> Iterator[Job]:
        while True:
            with counter.get_lock():
                i = counter.value
                counter.value += 1
            if i >= len(jobs):
                return
            yield jobs[i]

    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child runs its share and leaves without running the parent's cleanup
        os.close(read_end)
        _busy.append(True)
        code = 0

        def send(kind: bytes, text: str) -> None:
            os.write(write_end, kind + one_line(text).encode(errors="replace") + b"\n")

        try:
            for job in claimed():
                send(DONE, job(lambda line: send(SAID, line)))
        except OSError as exc:  # a full disk: the parent raises it, as where it runs a job itself
            with contextlib.suppress(OSError):
                send(FAILED, f"os:{exc.errno or 0}:{exc.strerror or exc}")
            code = 1
        except WorkbenchError as exc:  # the user's error: one line, the parent's to say
            with contextlib.suppress(OSError):
                send(FAILED, f"workbench:0:{exc}")
            code = 1
        except BaseException as exc:
            if not isinstance(exc, (KeyboardInterrupt, interrupt.Terminated)):  # the parent says those
                import traceback

                traceback.print_exc()  # a bug in a job: its traceback
            code = 1
        finally:
            os._exit(code)
    os.close(write_end)
    pending = b""

    def from_child(block: bool) -> None:
        nonlocal pending
        os.set_blocking(read_end, block)
        while True:
            try:
                chunk = os.read(read_end, 65536)
            except BlockingIOError:
                return
            if not chunk:
                return
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                kind, text = line[:1], line[1:].decode(errors="replace")
                if kind == FAILED:
                    what, code, why = text.split(":", 2)
                    if what == "os":
                        raise OSError(int(code) if code.isdigit() else 0, why)
                    raise WorkbenchError(why)
                (done if kind == DONE else say)(text)

    _busy.append(True)
    try:
        for job in claimed():
            done(job(lambda line: (say(line), from_child(block=False))))
            from_child(block=False)
        from_child(block=True)  # until the child closes its end
    except BaseException:
        os.kill(pid, signal.SIGTERM)  # the parent stops (an error, Ctrl-C, SIGTERM): so does the child
        raise
    finally:
        _busy.pop()
        os.close(read_end)
        _, status = os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError("a job in the forked process failed (see above)")
