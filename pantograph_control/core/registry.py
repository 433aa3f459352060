"""Name -> entry registries (``CONTROLLERS``, ``TRAJECTORIES``) filled by decorators in the entries' modules: a new
controller or trajectory is one new module plus its YAML section (docs/architecture.md)."""

from __future__ import annotations

import importlib
import pkgutil

from pantograph_control.core.schema import ConfigError

__all__ = ["Registry", "import_submodules"]


class Registry(dict):
    """An ordered mapping ``name -> entry`` (registration order); ``kind`` (``"controller"``) names it in errors."""

    def __init__(self, kind: str):
        super().__init__()
        self.kind = kind

    def add(self, name: str, entry):
        """Register ``entry`` under ``name``; a name may be registered once."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"{self.kind} name must be an identifier (it is a YAML key), got {name!r}")
        if name in self:
            raise ConfigError(f"{self.kind} {name!r} is already registered")
        self[name] = entry
        return entry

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
