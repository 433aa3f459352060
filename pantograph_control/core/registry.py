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
from types import MappingProxyType
from typing import Generic, Iterator, TypeVar

from pantograph_control.core.config import ConfigError

__all__ = ["Registry", "RegistrySections", "import_submodules"]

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


def _rebuild(cls, scalars: dict, sections: dict):
    """Unpickling helper of :class:`RegistrySections` (settings cross process boundaries in the study)."""
    return cls(**scalars, **sections)


class RegistrySections:
    """Base of a frozen YAML section with scalar fields plus one subsection per registry entry.

    Subclasses name their scalar fields in ``__slots__`` and :attr:`scalars`, validate in
    ``__init__`` and finish with :meth:`_freeze`. Subsections read as attributes
    (``settings.ffopid``) and live in :attr:`sections`, in registration order.
    """

    __slots__ = ("sections",)
    #: Names of the scalar fields (``type``, ``start_time_s``), in constructor order.
    scalars: tuple[str, ...] = ()

    @staticmethod
    def _fill_sections(registry: "Registry", given: dict, prefix: str, default, expected_class) -> dict:
        """One subsection per entry of ``registry``, in registration order.

        ``given`` holds some of them; a missing one is ``default(name, entry)``; each must be an
        instance of ``expected_class(entry)``. Raises ConfigError for an unknown or mistyped section.
        """
        unknown = sorted(set(given) - set(registry))
        if unknown:
            raise ConfigError(f"unknown {registry.kind} section(s) {unknown}; registered: {list(registry)}")
        full = {}
        for name, entry in registry.items():
            value = given.get(name)
            if value is None:
                value = default(name, entry)
            cls = expected_class(entry)
            if not isinstance(value, cls):
                raise ConfigError(f"{prefix}.{name} must be {cls.__name__}, got {type(value).__name__}")
            full[name] = value
        return full

    def _freeze(self, scalars: dict, sections: dict) -> None:
        for name, value in scalars.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "sections", MappingProxyType(dict(sections)))

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is immutable (tried to set {name!r})")

    def __getattr__(self, name: str):
        if name.startswith("_") or name == "sections" or name in self.scalars:
            raise AttributeError(name)
        try:
            return self.sections[name]
        except KeyError:
            raise AttributeError(f"{type(self).__name__} has no section {name!r}") from None

    def _scalar_values(self) -> dict:
        return {name: getattr(self, name) for name in self.scalars}

    def __eq__(self, other) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._scalar_values() == other._scalar_values() and dict(self.sections) == dict(other.sections)

    def __hash__(self) -> int:
        return hash((tuple(self._scalar_values().items()), tuple(self.sections.items())))

    def __reduce__(self):
        return (_rebuild, (type(self), self._scalar_values(), dict(self.sections)))

    def __repr__(self) -> str:
        parts = [f"{k}={v!r}" for k, v in (*self._scalar_values().items(), *self.sections.items())]
        return f"{type(self).__name__}({', '.join(parts)})"
