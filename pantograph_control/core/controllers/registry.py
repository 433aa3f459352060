"""The controller registry: ``CONTROLLERS[name]``, a controller class and the gains class of ``controller.<name>``
(importing :mod:`pantograph_control.core.controllers` registers the built-in ones)."""

from __future__ import annotations

from pantograph_control.core.registry import Entry, Registry

__all__ = ["CONTROLLERS", "ControllerEntry", "register_controller"]


class ControllerEntry(Entry):
    """A registered controller: a :class:`~pantograph_control.core.controllers.base.TrackingController` subclass
    and the ``IPIDGains`` subclass of ``controller.<name>`` (``settings_class``)."""

    controller_class = property(lambda self: self.cls)


#: Every controller, in registration order (the order of the YAML sections).
CONTROLLERS: Registry[ControllerEntry] = Registry("controller", "controller", ControllerEntry)


def register_controller(name: str, gains_class: type):
    """Class decorator: register a controller as ``name`` with its gains class (sets ``name``, ``gains_type``)."""

    def decorator(cls):
        cls.name, cls.gains_type = name, gains_class
        return CONTROLLERS.register(name, gains_class)(cls)

    return decorator
