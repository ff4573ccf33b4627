"""``python -m autopilot``: the flight controller process (same as ``quadsitl autopilot``)."""

import sys

from gcs_tools.cli import main

sys.exit(main(["autopilot", *sys.argv[1:]]))
