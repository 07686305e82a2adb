"""Ctrl-C and SIGTERM: during the trapezoid NLP (exit 130 or 143, the earlier --force result
untouched, no temporary left) and between the two halves of a --force replacement (the new
result whole, and the command says it was written)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.helpers import PROBLEMS
from workbench.cli import main

pytestmark = pytest.mark.e2e  # every test here runs the command or a whole solve

GOOD = '[robot]\nmodel = "scara"\n[manipulability]\npositions = [[0.7, 0.1, 0.5]]\n'


@pytest.fixture(autouse=True)
def _no_signal_left(monkeypatch):
    """The signal a test sends its own process stays recorded in workbench.interrupt after the
    command returns: put back what was there, or the next solve called outside the command
    in this process (another test's, on the same worker) raises it again."""
    from workbench import interrupt

    monkeypatch.setattr(interrupt, "_received", interrupt._received)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_nlp_ends_the_run_and_keeps_the_previous_result(tmp_path, sig, code):
    """Ctrl-C inside IPOPT (which CasADi turns into a failed solve) and SIGTERM: exit 130
    or 143, the earlier --force result untouched, no temporary folder left."""
    out = tmp_path / "out"
    out.mkdir()
    earlier = '{"earlier": true, "versions": {"workbench": "0"}}'  # a result of the workbench's
    (out / "summary.json").write_text(earlier)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    cmd = [sys.executable, "-m", "workbench.cli", "solve", str(PROBLEMS / "stairway.toml"), "--out", str(out)]
    proc = subprocess.Popen([*cmd, "--force", "--no-plots"], stderr=subprocess.PIPE, text=True, env=env)
    for line in proc.stderr:  # wait for the trapezoid NLP to start
        if "IPOPT" in line:
            break
    time.sleep(0.5)
    proc.send_signal(sig)
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == code, rest
    assert "nothing was written" in rest.strip().splitlines()[-1] and "Traceback" not in rest
    assert (out / "summary.json").read_text() == earlier
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("swap", [True, False])
def test_a_signal_while_the_result_is_replaced_says_it_was_written(tmp_path, capsys, monkeypatch, swap):
    """SIGINT arriving between the two halves of a --force replacement (injected there): the
    replacement completes, the new result is whole, and the command says it was written
    (exit 130), with paths swapped in one step and with two renames alike."""
    import workbench.results as results

    (tmp_path / "p.toml").write_text(GOOD)
    out = tmp_path / "out"
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots"]) == 0
    first = (out / "summary.json").read_text()
    real_exchange = results._exchange

    def exchange(a, b):
        os.kill(os.getpid(), signal.SIGINT)  # the signal arrives inside the replacement
        return real_exchange(a, b) if swap else False

    monkeypatch.setattr(results, "_exchange", exchange)
    capsys.readouterr()
    assert main(["solve", str(tmp_path / "p.toml"), "--out", str(out), "--no-plots", "--force"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"workbench: interrupted after {out} was written", err
    assert (out / "summary.json").read_text() != first and "versions" in (out / "summary.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.toml"]
