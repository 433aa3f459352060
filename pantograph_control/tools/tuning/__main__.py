"""``python -m pantograph_control.tools.tuning``."""

import sys

from pantograph_control.tools.tuning.cli import main

sys.exit(main())
