"""The ``--config`` option every tool shares (repeatable, layered as ``--params-file``): the one place a tool's
command line becomes :class:`~pantograph_control.core.settings.Settings` (docs/architecture.md, "Configuration")."""

from __future__ import annotations

import argparse

from pantograph_control.core.parameter_file import DEFAULT_CONFIG, find_share_file
from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import Settings, load_settings

__all__ = ["add_config_argument", "config_paths", "config_error_text", "settings_from_args"]


def add_config_argument(parser: argparse.ArgumentParser, what: str = "parameter file", repeatable: bool = True) -> None:
    """Add ``--config YAML`` (``repeatable``: later files win key by key, as repeated ``--params-file``; else the
    tool refuses a second file)."""
    layer = "; repeat to layer overlays" if repeatable else ""
    parser.add_argument("--config", action="append", default=None, metavar="YAML",
                        help=f"{what}{layer} (default: the package's config/pantograph.yaml)")


def config_paths(args: argparse.Namespace) -> tuple[str, ...]:
    """The ``--config`` files in order, none for the package default."""
    return tuple(args.config or ())


def settings_from_args(args: argparse.Namespace, *overlays, parser: argparse.ArgumentParser | None = None,
                       node_name: str | None = None) -> Settings:
    """Load ``--config`` (default: the package's file) with ``overlays`` after it; with ``parser``, a bad file
    exits with its message."""
    try:
        base = config_paths(args) or ((find_share_file(DEFAULT_CONFIG),) if overlays else ())
        return load_settings(*base, *overlays, node_name=node_name)
    except (ConfigError, OSError) as exc:
        if parser is None:
            raise
        parser.error(config_error_text(exc))


def config_error_text(exc: Exception) -> str:
    """What was wrong with a ``--config`` file, for ``parser.error``: its name and why it cannot be read."""
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"--config {exc.filename}: cannot read it ({exc.strerror}); expected a ROS 2 parameter YAML file"
    return f"--config: {exc}"
