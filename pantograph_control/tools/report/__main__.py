"""``python -m pantograph_control.tools.report``: the command line."""

from pantograph_control.tools.report.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
