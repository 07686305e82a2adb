"""``workbench app``: the live impedance page. The simulation's resting force is the two
springs in series (K_e K_P / (K_e + K_P) x depth) for the gains a slider sets; the page in
a real headless Chromium changes a slider and the app's state follows."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import PROBLEMS
from workbench.app import App, ImpedanceSim, free_port
from workbench.cli import main
from workbench.errors import WorkbenchError

PROBLEM = PROBLEMS / "impedance-plane.toml"
DEPTH = 0.02  # the problem's last point is 2 cm below the plane at z = 0.5 m


def series(K_e: float, K_P: float) -> float:
    return K_e * K_P / (K_e + K_P) * DEPTH


def settle(sim: ImpedanceSim, seconds: float) -> dict:
    for _ in range(int(np.ceil(seconds / (sim.steps * sim.dt)))):
        sim.advance()
    return sim.snapshot()


@pytest.fixture
def sim():
    """A simulation of its own per test (each test changes gains and targets)."""
    return ImpedanceSim(PROBLEM)


def test_the_resting_force_is_the_springs_in_series_for_the_gains_set(sim):
    sim.reset()
    assert sim.gains == {"M_d": 1.0, "K_D": 100.0, "K_P": 2500.0, "K_e": 1e4}  # the problem file's
    assert settle(sim, 2.0)["normal_force"] == pytest.approx(series(1e4, 2500.0), rel=1e-6)  # 40 N
    sim.set_gain("K_e", 20000.0)
    sim.set_gain("K_P", 5000.0)
    snap = settle(sim, 2.0)
    assert snap["normal_force"] == pytest.approx(series(2e4, 5000.0), rel=1e-6)
    assert snap["rest_force"] == pytest.approx(series(2e4, 5000.0), rel=1e-12)
    sim.set_target([0.59, 0.31, 0.55])  # above the plane: no contact at rest
    assert np.allclose(settle(sim, 2.0)["f"], 0.0, atol=1e-9)
    assert np.allclose(sim.snapshot()["tip"], [0.59, 0.31, 0.55], atol=1e-6)


def test_gains_the_control_period_cannot_hold_start_the_run_again_and_say_why():
    """K_D dt / M_d = 10 > 2: the sampled damping term alone makes the loop unstable."""
    sim = ImpedanceSim(PROBLEM)
    sim.set_gain("M_d", 0.1)
    sim.set_gain("K_D", 1000.0)
    sim.advance()
    snap = sim.snapshot()
    assert snap["message"].startswith("diverged: K_D/M_d or K_P/M_d is too large for the 1 ms control period")
    assert snap["t"] == 0.0 and np.allclose(snap["q"], sim.q0)
    sim.set_gain("M_d", 1.0)  # K_D dt / M_d = 1: stable again
    sim.advance()
    assert sim.snapshot()["message"] == "" and sim.snapshot()["t"] > 0


def test_gains_and_targets_out_of_range_are_refused(sim):
    with pytest.raises(WorkbenchError, match=r"K_P = 1e\+06 is outside"):
        sim.set_gain("K_P", 1e6)
    with pytest.raises(WorkbenchError, match="unknown gain 'K_I'"):
        sim.set_gain("K_I", 1.0)
    with pytest.raises(WorkbenchError, match="3 finite numbers"):
        sim.set_target([0.5, np.nan, 0.5])


def test_a_port_in_use_is_said_and_the_next_one_taken(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        said = []
        got = free_port("127.0.0.1", port, said.append)
        assert got != port and said[0] == f"port {port} on 127.0.0.1 is in use; trying {port + 1}"
        import workbench.app as app

        old = app.PORT_TRIES
        app.PORT_TRIES = 1
        try:
            with pytest.raises(WorkbenchError, match=f"ports {port} to {port} on 127.0.0.1 are all in use"):
                free_port("127.0.0.1", port, said.append)
            assert main(["app", str(PROBLEM), "--port", str(port)]) == 2  # the command: one line
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and f"ports {port} to {port} on 127.0.0.1 are all in use: pass --port" in err[0]
        finally:
            app.PORT_TRIES = old


@pytest.mark.parametrize(
    ("host", "port", "expected"),
    [
        ("127.0.0.1", 70000, "expected a port from 1 to"),
        ("127.0.0.1", 0, "expected a port from 1 to"),
        ("no-such-host.invalid", 8080, "no-such-host.invalid: not an address to serve on"),
        ("192.0.2.1", 8080, "192.0.2.1: not an address of this machine"),
    ],
)
def test_bad_addresses_are_one_line(host, port, expected):
    with pytest.raises(WorkbenchError, match=expected):
        free_port(host, port, lambda line: None)


def test_starting_again_rests_at_the_start_and_drops_the_frame_under_way(sim, monkeypatch):
    settle(sim, 0.5)
    sim.reset()
    snap = sim.snapshot()
    assert snap["t"] == 0.0 and np.allclose(snap["q"], sim.q0) and np.allclose(snap["f"], 0.0)
    assert np.allclose(snap["tip"], sim.robot.fk(sim.q0)[:3, 3])
    settle(sim, 0.5)
    real = sim._step_function

    def racing(gains):  # the button is pressed while the frame is computed
        F = real(gains)

        def run(x, U):
            out = F(x, U)
            sim.reset()
            return out

        return run

    monkeypatch.setattr(sim, "_step_function", racing)
    sim.advance()
    assert sim.snapshot()["t"] == 0.0 and np.allclose(sim.snapshot()["q"], sim.q0)


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("ct-joint", "plays with the impedance law; its [control] law is 'inverse_dynamics'"),
        ("clik-inverse", "it has no [control] table"),
    ],
)
def test_a_problem_without_the_impedance_law_is_one_line(name, expected, capsys):
    assert main(["app", name]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]


@pytest.mark.e2e
@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_the_command_serves_the_page_and_stops_cleanly_on_ctrl_c_and_sigterm(tmp_path, signum, status):
    """Served until a signal, then stopped cleanly with the status the other commands end
    with: 130 for Ctrl-C, 143 for SIGTERM."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench.cli", "app", str(PROBLEM), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("workbench app: impedance-plane at http://127.0.0.1:")
        address = line.split(" at ")[1].split()[0]
        page = urllib.request.urlopen(address, timeout=10).read().decode()
        assert "<html" in page.lower()
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == status and out.strip().endswith("workbench app: stopped")
    assert "Traceback" not in err


def _browser():
    """A headless Chromium driven by selenium, or the reason there is none."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not chromium or not driver:
        pytest.skip("no Chromium and ChromeDriver here (.ci/run installs Debian's chromium and chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is in the test extra")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--window-size=1280,800",
    ):
        options.add_argument(flag)
    return webdriver.Chrome(service=webdriver.ChromeService(executable_path=driver), options=options)


def wait_for(condition, timeout: float = 30.0, what: str = ""):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.e2e
def test_a_slider_moved_in_a_real_browser_changes_the_force_the_app_computes(tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    browser = _browser()
    app = App(ImpedanceSim(PROBLEM))
    try:
        address = app.start(port=free_port("127.0.0.1", 8180, lambda line: None), say=lambda line: None)
        browser.get(address)
        sliders = wait_for(lambda: browser.find_elements(By.CSS_SELECTOR, "[role=slider]"), what="the sliders")
        assert len(sliders) == 4
        k_p = sliders[2]
        assert float(k_p.get_attribute("aria-valuenow")) == 2500.0
        k_p.click()  # the click may move the thumb: the keys below set the value from there
        k_p.send_keys(Keys.HOME)  # K_P = 100 N/m
        k_p.send_keys(Keys.ARROW_RIGHT * 49)  # 49 steps of 100 N/m: 5000 N/m
        wait_for(lambda: app.sim.snapshot()["gains"]["K_P"] == 5000.0, what="K_P = 5000 in the app")
        expected = series(1e4, 5000.0)  # 66.7 N
        wait_for(
            lambda: abs(app.sim.snapshot()["normal_force"] - expected) < 0.05,
            what=f"the resting force {expected:.2f} N",
        )

        def shown() -> float | None:
            for field in browser.find_elements(By.CSS_SELECTOR, "input"):
                value = field.get_attribute("value")
                try:
                    if abs(float(value) - expected) < 0.05:
                        return float(value)
                except (TypeError, ValueError):
                    continue
            return None

        assert wait_for(shown, what="the page's force readout") == pytest.approx(expected, abs=0.05)
        shot = Path(os.environ.get("WORKBENCH_SCREENSHOTS", tmp_path)) / "app.png"
        shot.parent.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(shot))
        assert shot.stat().st_size > 10_000
    finally:
        browser.quit()
        app.stop()


def test_the_live_loop_is_the_control_stages_simulation_of_a_held_target(sim):
    """Three frames of the app against workbench.controllers.sim.simulate on the same plant,
    law and held target, from the same start: the same joints, time and contact force; the
    joint colours are |tau| / tau_max with tau = g - J_p^T f at rest."""
    from workbench.controllers.sim import Reference, simulate
    from workbench.trajectory import JointTrajectory, TaskTrajectory

    sim.reset()
    assert np.allclose(sim.target, [0.59, 0.31, 0.48]) and sim.phi == pytest.approx(0.3)  # the plan's last point
    assert sim.steps * sim.dt == pytest.approx(1.0 / 30, abs=1e-3)  # a frame: a 30th of a second
    for _ in range(3):
        sim.advance()
    snap = sim.snapshot()
    steps = 3 * sim.steps
    assert snap["t"] == pytest.approx(steps * sim.dt)
    t = np.arange(steps + 1) * sim.dt
    N = t.size
    c, s = np.cos(sim.phi), np.sin(sim.phi)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    zeros = np.zeros((N, 3))
    task = TaskTrajectory(
        t,
        np.tile(sim.target, (N, 1)),
        zeros,
        zeros,
        np.tile(R, (N, 1, 1)),
        zeros,
        zeros,
        np.full(N, sim.phi),
        np.zeros(N),
        np.zeros(N),
    )
    joints = JointTrajectory(t, np.tile(sim.q0, (N, 1)), np.zeros((N, 4)), np.zeros((N, 4)))
    log = simulate(sim.plant, sim.controller, Reference(joints, task), sim.q0)
    assert np.allclose(snap["q"], log.q[-1], atol=1e-12)
    assert np.allclose(snap["f"], log.f[-2], atol=1e-9)  # the force of the frame's last period
    assert snap["gains"] == sim.gains
    rest = settle(sim, 6.0)  # past the plot's 5 s window
    J = sim.robot.jacobian(rest["q"])[:3]
    tau = sim.robot.gravity(rest["q"]) - J.T @ rest["f"]
    assert np.allclose(rest["load"], np.minimum(np.abs(tau) / sim.robot.limits.tau_max, 1.0), atol=1e-6)
    assert np.allclose(rest["target"], sim.target) and rest["message"] == ""
    with sim.lock:
        history = list(sim.history)
    assert history[-1][0] == pytest.approx(rest["t"]) and rest["t"] - 5.0 <= history[0][0] <= rest["t"] - 5.0 + 0.04
    assert history[-1][1] == pytest.approx(rest["normal_force"]) and history[-1][2] == pytest.approx(40.0)


def test_the_port_range_and_the_last_try_are_said_exactly():
    import workbench.app as app

    assert free_port("127.0.0.1", 65535 - app.PORT_TRIES, lambda line: None) >= 65535 - app.PORT_TRIES
    with pytest.raises(WorkbenchError, match=f"expected a port from 1 to {65535 - app.PORT_TRIES}, got 65516"):
        free_port("127.0.0.1", 65536 - app.PORT_TRIES, lambda line: None)
    with socket.socket() as a, socket.socket() as b:
        a.bind(("127.0.0.1", 0))
        a.listen()
        port = a.getsockname()[1]
        try:
            b.bind(("127.0.0.1", port + 1))
            b.listen()
        except OSError:
            pytest.skip(f"port {port + 1} is taken by something else")
        old, app.PORT_TRIES = app.PORT_TRIES, 2
        said = []
        try:
            with pytest.raises(WorkbenchError, match=f"ports {port} to {port + 1} on 127.0.0.1 are all in use"):
                free_port("127.0.0.1", port, said.append)
        finally:
            app.PORT_TRIES = old
        assert said == [f"port {port} on 127.0.0.1 is in use; trying {port + 1}"]


def test_a_problem_error_names_the_file_and_a_law_without_a_plane_is_refused(tmp_path, capsys):
    text = PROBLEM.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("K_P = 2500.0", "K_P = -1.0"))
    assert main(["app", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"workbench: error: {bad}: control.K_P: expected")
    free = tmp_path / "free.toml"
    free.write_text(text[: text.index("[[control.planes]]")])
    assert main(["app", str(free)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a [[control.planes]] for the tip to press on" in err[0]


def test_a_new_simulation_says_nothing_and_port_1_is_a_port(sim):
    assert sim.snapshot()["message"] == "" and sim.snapshot()["t"] == 0.0
    try:
        free_port("127.0.0.1", 1, lambda line: None)
    except WorkbenchError as exc:  # not root: the low ports are refused, and said to be in use
        assert "expected a port" not in str(exc)


def _websocket(url: str, origin: str | None):
    """A viser client's websocket to the page with the given Origin header (a browser sends one)."""
    import viser
    from websockets.sync.client import connect

    headers = {"Origin": origin} if origin else {}
    return connect(url, subprotocols=[f"viser-v{viser.__version__}"], additional_headers=headers, open_timeout=10)


def test_a_page_of_another_origin_gets_no_state_and_the_own_page_does(sim):
    """A web page the user opens elsewhere (Origin http://evil.example, or a name rebound to
    127.0.0.1) is closed before any message; the page's own origin and a client without an
    Origin (no browser) get the scene."""
    from websockets.exceptions import ConnectionClosed

    app = App(sim)
    address = app.start("127.0.0.1", free_port("127.0.0.1", 18950, lambda _: None), say=lambda _: None)
    try:
        url = address.replace("http://", "ws://")
        port = address.rsplit(":", 1)[1]
        for origin in ("http://evil.example", f"http://rebound.example:{port}", "null"):
            with _websocket(url, origin) as ws:
                with pytest.raises(ConnectionClosed) as closed:
                    ws.recv(timeout=10)
                assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008, origin
        assert app.refused == 3
        for origin in (address, f"http://localhost:{port}", None):
            with _websocket(url, origin) as ws:
                assert len(ws.recv(timeout=10)) > 0, origin  # the scene's first message
        assert app.refused == 3
    finally:
        app.stop()


@pytest.mark.parametrize(
    ("host", "speed", "expected"),
    [
        ("", 1.0, "expected an address to serve on"),
        (" ", 1.0, "expected an address"),
        ("127.0.0.1", float("inf"), "expected a speed > 0 and <= 100"),
        ("127.0.0.1", 0.0, "expected a speed > 0"),
    ],
)
def test_an_empty_host_and_an_endless_speed_are_refused(sim, host, speed, expected):
    with pytest.raises(WorkbenchError, match=expected):
        App(sim, speed).start(host, 18990, say=lambda _: None)


def test_the_simulation_waits_for_a_browser_and_the_page_says_it_is_shared(sim):
    """With no client the loop does not step (t stays 0); a client connected, it runs and the
    page counts it; the page says the state is shared and draws the ground, the base frame
    with its axes labelled, and the tip's frame where the tip is."""
    app = App(sim)
    address = app.start("127.0.0.1", free_port("127.0.0.1", 18970, lambda _: None), say=lambda _: None)
    try:
        time.sleep(0.5)
        assert app.paused and sim.snapshot()["t"] == 0.0 and app.frames == 0
        with _websocket(address.replace("http://", "ws://"), address) as ws:
            ws.recv(timeout=10)
            wait_for(lambda: sim.snapshot()["t"] > 0.1, timeout=20, what="the simulation running")
            assert not app.paused
            assert app.viewers == 1
            wait_for(lambda: app.viewer_count.value == 1, timeout=10, what="one browser counted on the page")
        wait_for(lambda: app.paused, timeout=10, what="the simulation waiting again")
        t = sim.snapshot()["t"]
        time.sleep(0.3)
        assert sim.snapshot()["t"] == t
        texts = [h.content for h in app.server.gui._container_handle_from_uuid["root"]._children.values()
                 if hasattr(h, "content")]  # fmt: skip
        assert any("One simulation for every browser" in x for x in texts)
        assert [label.text for label in app.labels] == ["x", "y", "z", "base", "tip", "compliant plane"]
        assert app.ground is not None and app.base_frame is not None
        assert app.tip_frame.position == pytest.approx(sim.snapshot()["tip"])
    finally:
        app.stop()
