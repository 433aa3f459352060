"""``python -m pantograph_control.tools.report``: the command line."""

import sys

from pantograph_control.tools.report.cli import main

if __name__ == "__main__":
    sys.exit(main())
