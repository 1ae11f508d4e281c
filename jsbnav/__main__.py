"""``python -m jsbnav``: the same as the ``jsbnav`` command."""

import sys

from .cli import main

sys.exit(main())
