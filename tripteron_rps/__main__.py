"""``python -m tripteron_rps``: the `tripteron-rps` command."""

import sys

from .cli import main

sys.exit(main())
