"""Robot models: the report's SCARA and any URDF robot, behind one :class:`Robot`."""

from __future__ import annotations

from pathlib import Path

from ..errors import WorkbenchError
from .model import Functions, Limits, Robot

BUILTIN = ("scara",)

__all__ = ["BUILTIN", "Functions", "Limits", "Robot", "load"]


def load(name_or_path: str | Path, ee_frame: str | None = None) -> Robot:
    """``"scara"`` for the report's SCARA, or the path of a URDF file."""
    if str(name_or_path) == "scara":
        from .scara import scara

        return scara()
    path = Path(name_or_path)
    if path.suffix.lower() != ".urdf":
        raise WorkbenchError(
            f"unknown robot {str(name_or_path)!r}: expected one of {', '.join(BUILTIN)} or a .urdf path"
        )
    from .urdf import load_urdf

    return load_urdf(path, ee_frame)
