"""``python -m autopilot``: the flight controller process (the same command line as
``quadsitl autopilot``)."""

import sys

from .run import main

sys.exit(main())
