"""Registries: the variants of one concept (a task law, a resolver, ...) by the name a problem
file uses, so that adding a variant is one class with a ``name`` and a decorator."""

from __future__ import annotations

from typing import TypeVar

T = TypeVar("T", bound=type)


class Registry(dict):
    """``name -> class``; ``@REGISTRY.register`` adds a class under its ``name`` attribute."""

    def __init__(self, what: str) -> None:
        super().__init__()
        self.what = what

    def register(self, cls: T) -> T:
        if cls.name in self:
            raise ValueError(f"two {self.what}s named {cls.name!r}")
        self[cls.name] = cls
        return cls
