"""``python -m pantograph_control.tools.recording``: the command line."""

from pantograph_control.tools.recording.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
