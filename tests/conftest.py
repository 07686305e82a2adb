"""Session fixtures: the shared test robots and trajectories, built once per test run, and the
shipped problems solved once per session (shared by the xdist workers through files)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from tests.helpers import PLANAR3R_URDF, PROBLEMS, once_per_session
from workbench import robots
from workbench.robots.scara import URDF_PATH, motorless_pi

# the suite's share, the same examples every run; --hypothesis-profile=fuzz for a hunt
settings.register_profile("default", max_examples=25, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", max_examples=1000)
settings.load_profile("default")


@pytest.fixture(scope="session")
def scara() -> robots.Robot:
    return robots.load("scara")


@pytest.fixture(scope="session")
def scara_motorless(scara) -> robots.Robot:
    return scara.with_pi(motorless_pi(scara.pi))


@pytest.fixture(scope="session")
def scara_urdf() -> robots.Robot:
    return robots.load(URDF_PATH)


@pytest.fixture(scope="session")
def planar3r() -> robots.Robot:
    return robots.load(PLANAR3R_URDF)


@pytest.fixture(scope="session")
def ur5() -> robots.Robot:
    """The UR5 of example-robot-data (a 6-joint arm with a spherical wrist offset)."""
    from tests.helpers import example_robot_urdf

    return robots.load(example_robot_urdf("ur_description/urdf/ur5_robot.urdf"), "tool0")


def _plan(name: str, robot):
    from workbench.problem import read_problem_file
    from workbench.stages.plan import PlanStage

    problem = read_problem_file(PROBLEMS / name)
    return PlanStage().read(problem.tables["plan"], robot, problem)


@pytest.fixture(scope="session")
def stairway_spec(scara):
    """The plan stage's spec of problems/stairway.toml (path, limits, options)."""
    return _plan("stairway.toml", scara)


@pytest.fixture(scope="session")
def stairway_path(stairway_spec):
    return stairway_spec.path


@pytest.fixture(scope="session")
def stairway_task(stairway_path):
    """The stairway trajectory sampled at 1 kHz."""
    return stairway_path.sample(1000.0)


@pytest.fixture(scope="session")
def planar_task(planar3r):
    """The planar 3R arm's path (problems/planar3r-path.toml) at 1 kHz."""
    return _plan("planar3r-path.toml", planar3r).path.sample(1000.0)


@pytest.fixture(scope="session")
def scara_q0(scara, stairway_task):
    """Closed-form IK of the stairway's start, plus an initial joint error."""
    import numpy as np

    return scara.analytic_ik.point(stairway_task.p[0], stairway_task.phi[0], 1) + np.array([0.05, -0.05, 0.02, 0.1])


@pytest.fixture(scope="session")
def spatial3() -> robots.Robot:
    """A spatial 3-joint test URDF: unaligned axes, a prismatic joint, off-axis inertias."""
    from tests.helpers import ROOT

    return robots.load(ROOT / "tests" / "data" / "spatial3.urdf")


class Shipped:
    """``shipped(name, plots=False) -> (folder, summary)``: a shipped problem solved once per
    test session, whatever the number of xdist workers (see :func:`once_per_session`). The
    summary is the one ``solve`` returned (pickled), not a reading of summary.json, so a test
    can compare the two. ``shipped.progress(name, plots)``: the progress lines of that solve.
    The folder is shared by every test: a test that writes into a result copies it first."""

    def __init__(self, tmp_path_factory):
        self.factory = tmp_path_factory
        self.cache: dict = {}

    # solved with plots whoever asks first: a test that wants the plots of one of these and
    # another that does not share one solve (plots add files and timings, nothing else)
    PLOTTED = frozenset(
        (
            "stairway",
            "clik-inverse",
            "potentials-dls",
            "flexible-joint-ct",
            "flexible-link-step",
            "impedance-plane",
            "manipulability",
            "dls-singularity",
        )
    )

    def solved(self, name: str, plots: bool = False) -> tuple[Path, dict, list[str]]:
        plots = plots or name in self.PLOTTED
        if (name, plots) not in self.cache:

            def make(folder: Path):
                from workbench.solve import solve

                lines: list[str] = []
                out = folder / name
                summary = solve(PROBLEMS / f"{name}.toml", out, progress=lines.append, plots=plots)
                return out, summary, lines

            key = f"shipped-{name}-{'plots' if plots else 'no-plots'}"
            self.cache[name, plots] = once_per_session(self.factory, key, make)
        return self.cache[name, plots]

    def __call__(self, name: str, plots: bool = False) -> tuple[Path, dict]:
        out, summary, _ = self.solved(name, plots)
        return out, summary

    def progress(self, name: str, plots: bool = False) -> list[str]:
        return self.solved(name, plots)[2]


@pytest.fixture(scope="session")
def shipped(tmp_path_factory) -> Shipped:
    """A shipped problem solved once per test session (see :class:`Shipped`)."""
    return Shipped(tmp_path_factory)


@pytest.fixture(scope="session")
def stairway_reference(scara, stairway_spec, stairway_task):
    """The first 3 s of the stairway plan as a control reference (joints by the closed-form IK)."""
    from workbench.controllers.sim import Reference
    from workbench.ocp.joints import task_to_joints

    task = stairway_task.until(3.0)
    spec = stairway_spec
    joints = task_to_joints(scara, spec.path, task, spec.elbow, spec.limits, singular_ok=True)
    return Reference(joints, task)


@pytest.fixture(scope="session")
def payload_plant(scara):
    """The SCARA carrying the report's unknown 4 kg at the flange."""
    from workbench.controllers.plant import Payload, Plant

    return Plant.with_payload(scara, Payload(4.0))


def pytest_collection_modifyitems(config, items):
    """A test that asks for a shipped solve (the ``shipped`` fixture, directly or through
    another fixture) is end to end: marked e2e like those marked by hand."""
    for item in items:
        if "shipped" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.e2e)
