"""``python -m sitl``: the plant process (the same command line as ``quadsitl plant``)."""

import sys

from .cli import main

sys.exit(main())
