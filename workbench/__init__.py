"""workbench: optimization-centric planning and control for robot manipulators."""

__version__ = "0.1.0"
