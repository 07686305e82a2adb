"""The solve's progress: a bar redrawn in place on a terminal, every message a line elsewhere."""

from __future__ import annotations

import io

from workbench.progress import Progress


def test_a_terminal_gets_a_bar_that_ends_its_line_when_done():
    out = io.StringIO()
    progress = Progress(out, terminal=True)
    progress("plan: running")
    progress("plot 1/4: a.png")
    progress("plot 2/4: b.png")
    assert out.getvalue().endswith("\r\x1b[Kworkbench: plot [############------------] 2/4 b.png")
    progress("writing results")  # a plain message ends the bar's line first
    progress("plot 4/4: d.png")
    lines = out.getvalue().split("\n")
    assert lines[0] == "workbench: plan: running"
    assert lines[1].endswith("2/4 b.png") and lines[2] == "workbench: writing results"
    assert lines[3].endswith("[########################] 4/4 d.png") and lines[4] == ""


def test_a_log_gets_every_message_as_its_own_line():
    out = io.StringIO()
    progress = Progress(out, terminal=False)
    for message in ("plot 1/2: a.png", "plot 2/2: b.png", "wrote x"):
        progress(message)
    assert out.getvalue() == "workbench: plot 1/2: a.png\nworkbench: plot 2/2: b.png\nworkbench: wrote x\n"


def test_a_bar_of_one_step_is_full_and_plain_lines_after_a_bar_end_it_once():
    out = io.StringIO()
    progress = Progress(out, terminal=True)
    progress("plot 1/1: a.png")
    assert out.getvalue() == "\r\x1b[Kworkbench: plot [" + "#" * 24 + "] 1/1 a.png\n"
    progress("plot 1/3: a.png")
    progress("one")
    progress("two")  # the bar's line was ended once, not again
    assert out.getvalue().endswith("1/3 a.png\nworkbench: one\nworkbench: two\n")
