"""Name -> entry registries, filled by decorators in the modules that define the entries.

:data:`pantograph_control.core.controllers.CONTROLLERS` and
:data:`pantograph_control.core.trajectories.TRAJECTORIES` are instances. Every
consumer (settings, tuning, the study, the command lines, the parameter schema)
iterates a registry instead of naming its entries, so a new controller or
trajectory is one new module plus its YAML section (docs/architecture.md).
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Generic, Iterator, TypeVar

from pantograph_control.core.config import ConfigError

__all__ = ["Registry", "import_submodules"]

E = TypeVar("E")


class Registry(Generic[E]):
    """An ordered, read-mostly mapping ``name -> entry`` (registration order is kept).

    Parameters
    ----------
    kind : str
        What the entries are (``"controller"``), for error messages.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, E] = {}

    def add(self, name: str, entry: E) -> E:
        """Register ``entry`` under ``name``; a name may be registered once."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"{self.kind} name must be an identifier (it is a YAML key), got {name!r}")
        if name in self._entries:
            raise ConfigError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = entry
        return entry

    def remove(self, name: str) -> E:
        """Unregister ``name`` (tests that register a temporary entry clean up with this)."""
        return self._entries.pop(name)

    def names(self) -> tuple[str, ...]:
        """Registered names, in registration order."""
        return tuple(self._entries)

    def entry(self, name: str) -> E:
        """The entry of ``name``.

        Raises
        ------
        ConfigError
            For an unknown name; the message lists the valid ones.
        """
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise ConfigError(f"unknown {self.kind} {name!r}; valid names are {list(self._entries)}") from None

    def __contains__(self, name) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def items(self):
        """``(name, entry)`` pairs in registration order."""
        return list(self._entries.items())

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {list(self._entries)})"


def import_submodules(package_name: str, package_path) -> None:
    """Import every module of a package, so that a new module there registers itself on import."""
    for info in pkgutil.iter_modules(package_path):
        importlib.import_module(f"{package_name}.{info.name}")
