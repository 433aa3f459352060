"""The controller registry: ``CONTROLLERS[name] = (controller class, gains class)``.

A controller module registers its class with :func:`register_controller`; the
``controller.<name>`` YAML section is validated by the gains class. Importing
:mod:`pantograph_control.core.controllers` registers the built-in ones.
"""

from __future__ import annotations

from dataclasses import dataclass

from pantograph_control.core.registry import Registry

__all__ = ["CONTROLLERS", "ControllerEntry", "register_controller"]


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller: ``name`` (``controller.type`` and section), a
    :class:`~pantograph_control.core.controllers.base.TrackingController` subclass and the ``IPIDGains``
    subclass of ``controller.<name>``."""

    name: str
    controller_class: type
    settings_class: type  # the gains class: what the registry's sections hold, as TrajectoryEntry's

    def default_settings(self, **changes):
        """The gains class's defaults (what a missing YAML section means), with ``changes``."""
        return self.settings_class(**{"key": f"controller.{self.name}", **changes})


#: Every controller, in registration order (the order of the YAML sections).
CONTROLLERS: Registry[ControllerEntry] = Registry("controller")


def register_controller(name: str, gains_class: type):
    """Class decorator: register a controller as ``name`` with its gains class (sets ``name``, ``gains_type``)."""

    def decorator(cls):
        cls.name = name
        cls.gains_type = gains_class
        CONTROLLERS.add(name, ControllerEntry(name, cls, gains_class))
        return cls

    return decorator
