"""The shipped problem files (package data; `workbench list` shows them)."""
