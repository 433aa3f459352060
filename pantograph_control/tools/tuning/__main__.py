"""``python -m pantograph_control.tools.tuning``."""

from pantograph_control.tools.tuning.cli import main

raise SystemExit(main())
