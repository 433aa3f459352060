"""``pantograph_experiment`` and ``python -m pantograph_control.tools.experiment``: the command of :mod:`.study`."""

import sys

from pantograph_control.tools.study.cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
