"""``python -m pantograph_control.tools.recording``: the command line."""

import sys

from pantograph_control.tools.recording.cli import main

if __name__ == "__main__":
    sys.exit(main())
