"""``python -m mi_bandlimit <command>``: see :mod:`mi_bandlimit.cli`."""

import sys

from .cli import main

sys.exit(main())
