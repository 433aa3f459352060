"""Name -> entry registries (``CONTROLLERS``, ``TRAJECTORIES``) filled by decorators in the entries' modules: a new
controller or trajectory is one new module plus its YAML section (docs/architecture.md)."""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass, field
from typing import Any, Mapping

from pantograph_control.core.schema import ConfigError

__all__ = ["Entry", "Registry", "import_submodules"]


@dataclass(frozen=True)
class Entry:
    """One registered entry: ``name`` (its YAML key), its class ``cls``, the ``settings_class`` of ``<section>.<name>``
    and the ``preset`` of this name (what differs from the settings class's defaults)."""

    name: str
    cls: type
    settings_class: type
    section: str
    preset: Mapping[str, Any] = field(default_factory=dict)

    def default_settings(self, **changes):
        """The preset settings of this name (what a missing YAML section means), with ``changes``."""
        return self.settings_class(**{**self.preset, "key": f"{self.section}.{self.name}", **changes})


class Registry(dict):
    """An ordered mapping ``name -> entry`` (registration order); ``kind`` (``"controller"``) names it in errors,
    ``section`` is the YAML section of the entries' settings, ``entry_type`` the :class:`Entry` class it makes."""

    def __init__(self, kind: str, section: str = "", entry_type: type = Entry):
        super().__init__()
        self.kind, self.section, self.entry_type = kind, section, entry_type

    def add(self, name: str, entry):
        """Register ``entry`` under ``name``; a name may be registered once."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"{self.kind} name must be an identifier (it is a YAML key), got {name!r}")
        if name in self:
            raise ConfigError(f"{self.kind} {name!r} is already registered")
        self[name] = entry
        return entry

    def register(self, name: str, settings_class: type, **preset):
        """Class decorator: register the class as ``name`` with its settings class and preset."""

        def decorator(cls):
            self.add(name, self.entry_type(name, cls, settings_class, self.section, dict(preset)))
            return cls

        return decorator

    def names(self) -> tuple[str, ...]:
        """Registered names, in registration order."""
        return tuple(self)

    def entry(self, name: str):
        """The entry of ``name``; for an unknown name a ConfigError listing the valid ones."""
        try:
            return self[name]
        except (KeyError, TypeError):
            raise ConfigError(f"unknown {self.kind} {name!r}; valid names are {list(self)}") from None


def import_submodules(package_name: str, package_path) -> None:
    """Import every module of a package, so that a new module there registers itself on import."""
    for info in pkgutil.iter_modules(package_path):
        importlib.import_module(f"{package_name}.{info.name}")
