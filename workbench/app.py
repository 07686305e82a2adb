"""``workbench app PROBLEM``: a live page to play with impedance control (the report's
future work #3).

The problem's ``[control]`` must be the impedance law with a ``[[control.planes]]``. The
robot is simulated under that law against the compliant plane, at real time (or
``speed`` times faster), with the step the control stage runs (RK4 plant, one CasADi
mapaccum call per frame). A viser server shows it in a browser on 127.0.0.1: drag the
target for the tip, move the sliders for M_d, K_D, K_P (every task component alike) and the
plane's stiffness K_e, and watch the robot and the contact force respond. At rest, pressed
into the plane, the force is the two springs in series, K_e K_P / (K_e + K_P) x depth,
which the page shows beside the simulated one.

There is one simulation behind the page: every browser that opens it sees and moves the
same robot, target and sliders (the page says so, with how many are connected), and the
simulation waits while no browser is connected. The scene has the ground (the base's
xy-plane, a 0.1 m grid), the base frame with its axes labelled and the tip's frame.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import io
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .errors import WorkbenchError
from .ocp.stepping import runaway
from .tasks import REFERENCE

FPS = 30.0
HISTORY_S = 5.0  # the force plot's window
SLIDERS = {  # gain: (label, min, max, step)
    "M_d": ("M_d [kg]", 0.1, 10.0, 0.1),
    "K_D": ("K_D [N s/m]", 0.0, 1000.0, 5.0),
    "K_P": ("K_P [N/m]", 100.0, 20000.0, 100.0),
    "K_e": ("plane K_e [N/m]", 500.0, 100000.0, 500.0),
}
PORT_TRIES = 20
MAX_SPEED = 100.0  # times real time: beyond, a frame is more steps than the page can follow


def _rotation_z(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ImpedanceSim:
    """The simulation behind the page: the state, the gains, the target; thread safe."""

    def __init__(self, problem: str | Path, include: tuple[Path, ...] = ()):
        from .controllers.interaction import Impedance
        from .problem import read_problem_file
        from .solve import read_specs

        path = Path(problem)
        file = read_problem_file(path, include)
        try:
            robot, specs = read_specs(file)
        except WorkbenchError as exc:
            raise exc.located(str(file.path)) from None
        control = specs.get("control")
        law = control.main.controller.law if control else None
        if not isinstance(law, Impedance):
            what = f"its [control] law is {law.name!r}" if law is not None else "it has no [control] table"
            raise WorkbenchError(f"{path}: workbench app plays with the impedance law; {what}")
        planes = getattr(control.plant.environment, "planes", ())
        if not planes:
            raise WorkbenchError(f"{path}: workbench app needs a [[control.planes]] for the tip to press on")
        self.name = path.stem
        self.robot = robot
        self.plant = control.plant
        self.controller = control.main.controller
        self.dt = 1.0 / specs["plan"].rate
        last = specs["plan"].path.points[-1]
        self.target = np.asarray(last.p, dtype=float)
        self.phi = float(last.angle)
        self.q0 = np.asarray(specs["plan"].q_start, dtype=float)
        self.gains = {
            "M_d": float(np.mean(np.diag(law.M_d))),
            "K_D": float(np.mean(np.diag(law.K_D))),
            "K_P": float(np.mean(np.diag(law.K_P))),
            "K_e": float(planes[0].stiffness),
        }
        self.lock = threading.Lock()
        self.steps = max(1, int(round(1.0 / (FPS * self.dt))))
        self._built: dict | None = None
        self.message = ""
        self.reset()

    # -- what the page reads ------------------------------------------------------------------
    @property
    def plane(self):
        return self.plant.environment.planes[0]

    def rest_force(self) -> float:
        """The normal force at rest with the tip's target pressed ``depth`` into the plane:
        K_e K_P / (K_e + K_P) x depth (0 when the target is outside it)."""
        depth = float((self.plane.point - self.target) @ self.plane.normal)
        K_e, K_P = self.gains["K_e"], self.gains["K_P"]
        return K_e * K_P / (K_e + K_P) * max(depth, 0.0)

    def snapshot(self) -> dict:
        """The state as plain numbers: time, joints, tip, contact force, gains, target."""
        with self.lock:
            return {
                "t": self.t,
                "q": self.q.copy(),
                "tip": self.tip.copy(),
                "f": self.f.copy(),
                "normal_force": float(self.f @ self.plane.normal),
                "rest_force": self.rest_force(),
                "gains": dict(self.gains),
                "target": self.target.copy(),
                "load": self.load.copy(),
                "message": self.message,
            }

    # -- what the page changes -----------------------------------------------------------------
    def set_gain(self, name: str, value: float) -> None:
        if name not in SLIDERS:
            raise WorkbenchError(f"unknown gain {name!r}: expected one of {', '.join(SLIDERS)}")
        lo, hi = SLIDERS[name][1:3]
        if not lo <= value <= hi:
            raise WorkbenchError(f"{name} = {value:g} is outside [{lo:g}, {hi:g}]")
        with self.lock:
            self.gains[name] = float(value)

    def set_target(self, p) -> None:
        p = np.asarray(p, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise WorkbenchError(f"expected a target of 3 finite numbers, got {p.tolist()}")
        with self.lock:
            self.target = p

    def reset(self) -> None:
        """Back to the start: the plan's first joints at rest."""
        from .controllers.sim import state_layout

        with self.lock:
            law = self.controller.law
            nc = law.state_size(self.robot)
            xc0 = law.initial_state(self.robot, self.controller.model_pi(self.plant), self.q0)
            n = self.robot.n
            self.x = state_layout(n, nc).pack(q=self.q0[None], dq=np.zeros((1, n)), xc=xc0[None], f_s=np.zeros((1, 3)))[
                0
            ]
            self.generation = getattr(self, "generation", 0) + 1  # a frame under way is dropped
            self.t = 0.0
            self.q = self.q0.copy()
            self.tip = self.robot.fk(self.q0)[:3, 3]
            self.f = np.zeros(3)
            self.load = np.zeros(self.robot.n)
            self.history: list[tuple[float, float, float]] = []

    # -- the loop ----------------------------------------------------------------------------
    def _step_function(self, gains: dict):
        """The mapaccum of ``steps`` control periods at these gains (rebuilt when they change)."""
        if self._built is not None and self._built["gains"] == gains:
            return self._built["F"]
        from .controllers.environment import Planes
        from .controllers.sim import Controller, control_step

        m = len(self.controller.law.task)
        law = dataclasses.replace(self.controller.law, **{k: np.eye(m) * gains[k] for k in ("M_d", "K_D", "K_P")})
        controller = Controller(self.robot, law, self.controller.resolver, self.controller.limits)
        planes = self.plant.environment.planes
        plant = dataclasses.replace(
            self.plant, environment=Planes((dataclasses.replace(planes[0], stiffness=gains["K_e"]), *planes[1:]))
        )
        F = control_step(plant, controller, self.dt).mapaccum(self.steps)
        self._built = {"gains": dict(gains), "F": F, "plant": plant}
        return F

    def _row(self, q: np.ndarray, target: np.ndarray) -> np.ndarray:
        """One input row of the simulator's step: the target held still (zero velocity and
        acceleration), no noise."""
        from .controllers.sim import input_layout

        n, one = self.robot.n, np.ones((1, 1))
        zeros = np.zeros((1, n))
        ref = REFERENCE.pack(
            p=target[None], dp=np.zeros((1, 3)), ddp=np.zeros((1, 3)), R=_rotation_z(self.phi).T.reshape(1, 9),
            omega=np.zeros((1, 3)), domega=np.zeros((1, 3)), phi=self.phi * one, dphi=0 * one, ddphi=0 * one,
        )  # fmt: skip
        window = self.controller.resolver.window
        layout = input_layout(n, window)
        now = np.concatenate([q[None], zeros, zeros, ref], axis=1)  # held: every row ahead is this one
        ahead, noise = np.tile(now, (1, window - 1)), np.zeros((1, layout.sizes["noise"]))
        return layout.pack(q_d=q[None], dq_d=zeros, ddq_d=zeros, ref=ref, ahead=ahead, noise=noise)[0]

    def advance(self) -> None:
        """One frame: ``steps`` control periods at the current gains and target."""
        from .controllers.sim import log_layout

        with self.lock:
            gains, target, x, generation = dict(self.gains), self.target.copy(), self.x.copy(), self.generation
        from .controllers.laws import sampled_radius

        F = self._step_function(gains)
        n = self.robot.n
        U = np.tile(self._row(x[:n], target), (self.steps, 1)).T
        X, logs = F(x, U)
        X, logs = np.asarray(X), np.asarray(logs)
        last = log_layout(n, x.size - 2 * n - 3).split(logs[:, -1])
        # the sampled impedance loop unstable at these gains (the saturating motors keep the
        # state bounded, so it does not run away: it shakes), or a state that ran away anyway
        unstable = sampled_radius(gains["K_P"] / gains["M_d"], gains["K_D"] / gains["M_d"], self.dt) > 1
        if unstable or runaway(X.T, X[: 2 * n].T).any():
            self.reset()
            with self.lock:
                self.message = (
                    f"diverged: K_D/M_d or K_P/M_d is too large for the {self.dt * 1e3:g} ms control period; "
                    "started again"
                )
            return
        tau_max = self.robot.limits.tau_max
        with self.lock:
            if generation != self.generation:  # started again meanwhile
                return
            self.x = X[:, -1].copy()
            self.t += self.steps * self.dt
            self.q = self.x[:n].copy()
            self.tip = self.robot.fk(self.q)[:3, 3]
            self.f = np.asarray(last["f"]).ravel()
            self.load = np.clip(np.abs(np.asarray(last["tau"]).ravel()) / tau_max, 0.0, 1.0)
            self.history.append((self.t, float(self.f @ self.plane.normal), self.rest_force()))
            while self.history and self.history[0][0] < self.t - HISTORY_S:
                self.history.pop(0)
            self.message = ""


def _quaternion(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (scipy), as viser takes an orientation."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def free_port(host: str, port: int, say: Callable[[str], None]) -> int:
    """``port``, or the next free one after it (saying which is in use); one clear error
    when none of PORT_TRIES is free."""
    if not 1 <= port <= 65535 - PORT_TRIES:
        raise WorkbenchError(f"expected a port from 1 to {65535 - PORT_TRIES}, got {port}")
    for candidate in range(port, port + PORT_TRIES):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
            try:
                s.bind((host, candidate))
                return candidate
            except socket.gaierror as exc:
                raise WorkbenchError(f"{host}: not an address to serve on ({exc.strerror or exc})") from None
            except OSError as exc:
                if exc.errno == errno.EADDRNOTAVAIL:
                    raise WorkbenchError(f"{host}: not an address of this machine") from None
                if candidate + 1 < port + PORT_TRIES:
                    say(f"port {candidate} on {host} is in use; trying {candidate + 1}")
    raise WorkbenchError(f"ports {port} to {port + PORT_TRIES - 1} on {host} are all in use: pass --port")


def _literal(origin: str) -> bool:
    """Whether an origin's host is an IP address (a name may be rebound to this machine)."""
    import ipaddress
    from urllib.parse import urlsplit

    try:
        ipaddress.ip_address(urlsplit(origin).hostname or "")
    except ValueError:
        return False
    return True


class App:
    """The viser page over an :class:`ImpedanceSim`: start() serves it, stop() ends it."""

    def __init__(self, sim: ImpedanceSim, speed: float = 1.0):
        if not 0 < speed <= MAX_SPEED:
            raise WorkbenchError(f"expected a speed > 0 and <= {MAX_SPEED:g}, got {speed:g}")
        self.sim = sim
        self.speed = speed
        self.server = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.paused = True  # no browser connected: the simulation waits
        self._viewers: set = set()  # the connections of this page's own origin, open now
        self.refused = 0  # websockets of a foreign origin closed
        self._top = 50.0  # [N] the force plot's upper end

    def start(self, host: str = "127.0.0.1", port: int = 8080, say: Callable[[str], None] = print) -> str:
        """Serve the page and start the simulation; returns the page's address."""
        try:
            import viser
        except ImportError:
            raise WorkbenchError("workbench app needs viser (pip install viser)") from None
        if not host.strip():
            raise WorkbenchError("expected an address to serve on (127.0.0.1 by default; 0.0.0.0 for every interface)")
        port = free_port(host, port, say)
        with contextlib.redirect_stdout(io.StringIO()):  # viser's own banner: the address is said below
            self.server = viser.ViserServer(host=host, port=port, label=f"workbench: {self.sim.name}", verbose=False)
        self._only_own_origin(host)
        self._build()
        self._thread = threading.Thread(target=self._run, name="impedance-sim", daemon=True)
        self._thread.start()
        return f"http://{host}:{self.server.get_port()}"

    def _only_own_origin(self, host: str) -> None:
        """Close every websocket a page of another origin opens, before the scene is sent: a
        web page the user opens elsewhere must not read the state (viser has no option for it;
        its first connection callback runs before any message goes out). The origin must be
        this page's own address, with a host name of this machine's (DNS rebinding gives a
        foreign name with the same Host header). A client that sends no Origin is no browser."""
        websock = self.server._websock_server
        port = self.server.get_port()
        hosts = {"localhost", "127.0.0.1", "[::1]", host if ":" not in host else f"[{host}]"}
        allowed = {f"http://{h}:{port}" for h in hosts}

        async def check(conn) -> None:
            connection = websock._live_connections.get(conn.client_id)
            headers = connection.request.headers if connection is not None else {}
            origin, own = headers.get("Origin"), f"http://{headers.get('Host', '')}".lower()
            if origin is not None and origin.lower() not in allowed and not (origin.lower() == own and _literal(own)):
                self.refused += 1
                await connection.close(1008, "this page's origin is not allowed")
            else:
                self._viewers.add(conn.client_id)

        async def gone(conn) -> None:
            self._viewers.discard(conn.client_id)

        websock._client_connect_cb.insert(0, check)
        websock.on_client_disconnect(gone)

    @property
    def viewers(self) -> int:
        """How many pages are connected (of this page's own origin)."""
        return len(self._viewers)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self.server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()
                time.sleep(0.1)  # its thread says "Server stopped" as it ends

    # -- the page ------------------------------------------------------------------------------
    def _build(self) -> None:
        sim, server = self.sim, self.server
        gui, scene = server.gui, server.scene
        gui.add_markdown(
            "Impedance control against a compliant plane. Drag the target (the gizmo) for the tip; "
            "the sliders set M_d, K_D, K_P on every task component and the plane's stiffness."
        )
        gui.add_markdown(
            "**One simulation for every browser:** whoever else opens this page sees and moves the "
            "same robot, target and sliders. It waits while no browser is connected."
        )
        self.viewer_count = gui.add_number("browsers on this page", initial_value=0, step=1, disabled=True)
        self.sliders = {}
        for key, (label, lo, hi, step) in SLIDERS.items():
            value = float(np.clip(sim.gains[key], lo, hi))
            slider = gui.add_slider(label, min=lo, max=hi, step=step, initial_value=value)
            slider.on_update(lambda event, key=key, slider=slider: sim.set_gain(key, float(slider.value)))
            self.sliders[key] = slider
        self.readout = gui.add_number("normal force [N]", initial_value=0.0, step=0.01, disabled=True)
        self.rest = gui.add_number("at rest, springs in series [N]", initial_value=0.0, step=0.01, disabled=True)
        self.clock = gui.add_number("t [s]", initial_value=0.0, step=0.01, disabled=True)
        self.note = gui.add_text("status", initial_value="running", disabled=True)
        reset = gui.add_button("start again")
        reset.on_click(lambda event: sim.reset())
        self.plot = gui.add_uplot(
            data=(np.zeros(2), np.zeros(2), np.zeros(2)),
            series=(
                {"label": "t [s]"},
                {"label": "normal force [N]", "stroke": "purple", "width": 2},
                {"label": "at rest [N]", "stroke": "gray", "dash": [6, 4]},
            ),
            title="contact force [N] over the last 5 s",
            scales={"x": {"time": False, "range": [-HISTORY_S, 0.0]}, "y": {"time": False, "range": [0.0, 50.0]}},
            aspect=1.6,
        )
        snap = sim.snapshot()
        from .animate import plane_square

        corners = plane_square(sim.plane.point, sim.plane.normal, sim.target[None], 0.3)
        c = corners.mean(axis=0)  # the target's foot on the plane: the camera looks there
        scene.add_mesh_simple(
            "/plane",
            corners.astype(np.float32),
            np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            color=(80, 190, 220),
            opacity=0.35,
            side="double",
        )
        base = sim.robot.skeleton(sim.q0)[0]
        self.ground = scene.add_grid(
            "/ground", width=2.0, height=2.0, cell_size=0.1, section_size=0.5, position=(0.0, 0.0, float(base[2]))
        )
        self.base_frame = scene.add_frame("/base", axes_length=0.2, axes_radius=0.006, position=tuple(base))
        self.labels = [
            scene.add_label(f"/base/{axis}", axis, position=tuple(0.24 * e))
            for axis, e in zip("xyz", np.eye(3), strict=True)
        ] + [scene.add_label("/base/name", "base", position=(0.0, 0.0, -0.05))]
        self.tip_frame = scene.add_frame("/tip_frame", axes_length=0.08, axes_radius=0.004, position=tuple(snap["tip"]))
        self.labels += [
            scene.add_label("/tip_frame/name", "tip", position=(0.0, 0.0, 0.05)),
            scene.add_label("/plane_name", "compliant plane", position=tuple(corners[0])),
        ]
        self.links = scene.add_line_segments("/robot/links", self._segments(snap["q"]), (60, 60, 60), thickness=0.02)
        self.joints = scene.add_point_cloud(
            "/robot/joints",
            self._origins(snap["q"]),
            colors=self._colours(snap["load"]),
            point_size=0.05,
            point_shape="circle",
        )
        self.tip = scene.add_icosphere("/robot/tip", radius=0.015, color=(220, 40, 40), position=snap["tip"])
        self.arrow = scene.add_line_segments(
            "/force", np.array([[snap["tip"], snap["tip"]]]), (200, 0, 200), thickness=0.02
        )
        self.target = scene.add_transform_controls(
            "/target", scale=0.25, disable_rotations=True, position=tuple(sim.target)
        )
        self.target.on_update(lambda event: sim.set_target(np.asarray(self.target.position)))
        reach = float(np.linalg.norm(sim.target - sim.robot.fk(sim.q0)[:3, 3])) + 0.8
        server.initial_camera.look_at = tuple(c)
        server.initial_camera.position = tuple(c + reach * np.array([0.9, -1.1, 0.8]))

    def _segments(self, q: np.ndarray) -> np.ndarray:
        sk = self.sim.robot.skeleton(q)
        return np.stack([sk[:-1], sk[1:]], axis=1).astype(np.float32)

    def _origins(self, q: np.ndarray) -> np.ndarray:
        return self.sim.robot.skeleton(q)[2:-1:2].astype(np.float32)

    @staticmethod
    def _colours(load: np.ndarray) -> np.ndarray:
        """Green to red by |tau| / tau_max, as in the animations."""
        load = np.clip(load, 0.0, 1.0)[:, None]
        return ((1 - load) * np.array([40, 170, 60]) + load * np.array([220, 40, 40])).astype(np.uint8)

    def _draw(self) -> None:
        snap = self.sim.snapshot()
        self.links.points = self._segments(snap["q"])
        self.joints.points = self._origins(snap["q"])
        self.joints.colors = self._colours(snap["load"])
        self.tip.position = tuple(snap["tip"])
        self.tip_frame.position = tuple(snap["tip"])
        self.tip_frame.wxyz = tuple(_quaternion(self.sim.robot.fk(snap["q"])[:3, :3]))
        self.viewer_count.value = self.viewers
        self.arrow.points = np.array([[snap["tip"], snap["tip"] + 0.005 * snap["f"]]], dtype=np.float32)  # 40 N = 0.2 m
        self.readout.value = round(snap["normal_force"], 2)
        self.rest.value = round(snap["rest_force"], 2)
        self.clock.value = round(snap["t"], 2)
        self.note.value = snap["message"] or "running"
        with self.sim.lock:
            history = np.array(self.sim.history) if self.sim.history else np.zeros((2, 3))
        if len(history) >= 2:  # the last seconds, at times relative to now (a fixed x range)
            self.plot.data = (history[:, 0] - history[-1, 0], history[:, 1], history[:, 2])
            top = float(np.ceil(max(10.0, 1.25 * np.abs(history[:, 1:]).max()) / 10.0) * 10.0)
            if top != self._top:  # rescaled only when the force outgrows it or shrinks a lot
                if top > self._top or top < 0.5 * self._top:
                    self._top = top
                    self.plot.scales = {
                        "x": {"time": False, "range": [-HISTORY_S, 0.0]},
                        "y": {"time": False, "range": [0.0, top]},
                    }

    def _run(self) -> None:
        period = self.sim.steps * self.sim.dt / self.speed
        next_frame = time.perf_counter()
        while not self._stop.is_set():
            if not self._viewers:  # nobody watching: the simulation waits for a browser
                self.paused = True
                self._stop.wait(0.1)
                next_frame = time.perf_counter()
                continue
            self.paused = False
            try:
                self.sim.advance()
                self._draw()
            except Exception as exc:  # a frame that fails is said on the page; the page goes on
                self.sim.message = f"{type(exc).__name__}: {exc}"
                print(f"workbench app: {self.sim.message}", file=sys.stderr)
                self._stop.wait(1.0)
            self.frames += 1
            next_frame += period
            delay = next_frame - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_frame = time.perf_counter()  # behind real time: do not try to catch up


def run(
    problem: str | Path, host: str = "127.0.0.1", port: int = 8080, speed: float = 1.0, include: tuple[Path, ...] = ()
) -> int:
    """The command: serve until Ctrl-C (exit status 130) or SIGTERM (143), as the other
    commands end on them, after stopping cleanly."""
    from . import interrupt

    app = App(ImpedanceSim(problem, include), speed)
    address = app.start(host, port, say=lambda line: print(f"workbench: {line}", file=sys.stderr))
    print(f"workbench app: {app.sim.name} at {address} (open it in a browser; Ctrl-C stops)", flush=True)
    status = 0
    try:
        while True:
            time.sleep(0.2)
            interrupt.check()
    except KeyboardInterrupt:
        status = 130
    except interrupt.Terminated:
        status = 143
    finally:
        app.stop()
    print("workbench app: stopped", flush=True)
    return status
