"""``python -m auvnav``: the command line (the same as the ``auvnav`` script)."""

import sys

from .cli import main

sys.exit(main())
