"""``pantograph_experiment`` and ``python -m pantograph_control.tools.experiment``: the study's entry point.

The study lives in :mod:`pantograph_control.tools.study`; this module keeps the command
and the import path of earlier releases.
"""

import sys

from pantograph_control.tools.study import *  # noqa: F401,F403
from pantograph_control.tools.study import __all__ as _study_all
from pantograph_control.tools.study import main

__all__ = list(_study_all)

if __name__ == "__main__":
    sys.exit(main())
