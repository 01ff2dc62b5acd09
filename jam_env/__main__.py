"""``python -m jam_env``: see :mod:`jam_env.cli`."""

import sys

from .cli import main

sys.exit(main())
