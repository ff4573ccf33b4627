"""``python -m sitl``: the plant process (same as ``quadsitl plant``)."""

import sys

from gcs_tools.cli import main

sys.exit(main(["plant", *sys.argv[1:]]))
