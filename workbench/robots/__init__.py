"""Robot models: the report's SCARA and any URDF robot, behind one :class:`Robot`."""

from __future__ import annotations

import hashlib
from pathlib import Path

from ..errors import WorkbenchError
from .model import Functions, Limits, Robot

BUILTIN = ("scara",)
EXAMPLE_ROBOT_DATA = "example-robot-data:"

__all__ = [
    "BUILTIN",
    "EXAMPLE_ROBOT_DATA",
    "Functions",
    "Limits",
    "Robot",
    "describe",
    "example_robot_data",
    "load",
    "load_described",
]


def describe(robot: Robot) -> dict:
    """What a result records of its robot, enough to load it again (:func:`load_described`)."""
    return {
        "name": robot.name,
        "n": robot.n,
        "joint_names": list(robot.joint_names),
        "joint_kinds": list(robot.joint_kinds),
        "model": robot.info.get("urdf", "scara"),
        "ee_frame": robot.info.get("ee_frame"),
    }


def load_described(description: dict) -> Robot:
    """The robot :func:`describe` recorded (its model and end-effector frame)."""
    return load(description["model"], description.get("ee_frame"))


def example_robot_data(relative: str) -> Path:
    """The path of a URDF of the example-robot-data package (``pip install 'workbench[arms]'``).

    ``relative`` is under the package's ``robots`` folder, e.g.
    ``ur_description/urdf/ur5_robot.urdf``; the package lays its files out under cmeel.prefix.
    """
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise WorkbenchError(
            "example-robot-data is not installed: pip install 'workbench[arms]' (or example-robot-data)", "model"
        ) from None
    base = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    path = (base / relative).resolve()
    if base.resolve() not in path.parents or path.suffix.lower() != ".urdf" or not path.is_file():
        folder = (base / relative).parent
        if folder.is_dir() and base.resolve() in folder.resolve().parents:  # the files beside the asked one
            found = sorted(str(p.relative_to(base)) for p in folder.glob("*.urdf"))
        else:
            found = sorted(p.name + "/" for p in base.iterdir() if p.is_dir())
        raise WorkbenchError(f"no URDF {relative!r} in example-robot-data; it has {', '.join(found)}", "model")
    return path


def load(name_or_path: str | Path, ee_frame: str | None = None) -> Robot:
    """``"scara"`` for the report's SCARA, ``"example-robot-data:<path>"``, or the path of a URDF file."""
    if str(name_or_path) == "scara":
        return _loaded("scara", None, "")
    if str(name_or_path).startswith(EXAMPLE_ROBOT_DATA):
        name_or_path = example_robot_data(str(name_or_path)[len(EXAMPLE_ROBOT_DATA) :])
    path = Path(name_or_path)
    if path.suffix.lower() != ".urdf":
        raise WorkbenchError(
            f"unknown robot {str(name_or_path)!r}: expected one of {', '.join(BUILTIN)} or a .urdf path"
        )
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:  # the loader names what is wrong with the path
        from .urdf import load_urdf

        return load_urdf(path, ee_frame)
    return _loaded(str(path), ee_frame, digest)


_LOADED: dict[tuple[str, str | None, str], Robot] = {}


def _loaded(model: str, ee_frame: str | None, digest: str) -> Robot:
    """A robot loaded once per process for each model, end-effector frame and URDF content:
    a Robot is immutable and builds its CasADi Functions on first use, so the solves of a
    test session or of a sweep's worker share them instead of deriving them again."""
    key = (model, ee_frame, digest)
    if key not in _LOADED:
        if model == "scara":
            from .scara import scara

            _LOADED[key] = scara()
        else:
            from .urdf import load_urdf

            _LOADED[key] = load_urdf(Path(model), ee_frame)
    return _LOADED[key]
